"""Learning: sensor views, autoencoders (torch), GP policies (GPflow fit, numpy online posterior), LIRA.

Import the submodules you need: ``observation`` and ``gp`` need numpy/scipy only, ``encoders`` and
``policy_set`` need torch, and TensorFlow/GPflow load only inside the fitting functions.
"""
