"""Forward substitution on the leading block of a larger buffer, without copying it.

scipy's ``solve_triangular`` copies a strided view (7 ms at 2000 points); BLAS ``dtrsv``/``dtrsm``
take a leading dimension, so the growing Cholesky factor can live in a preallocated buffer and be
extended in place. The routines come from scipy's own BLAS (``scipy.linalg.cython_blas``).
"""

from __future__ import annotations

import ctypes

import numpy as np
from scipy.linalg import cython_blas

_c = ctypes.c_char_p
_i = ctypes.POINTER(ctypes.c_int)
_p = ctypes.c_void_p


def _blas(name: str, *argtypes: object) -> ctypes._CFuncPtr:
    capsule = cython_blas.__pyx_capi__[name]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return ctypes.CFUNCTYPE(None, *argtypes)(get_pointer(capsule, get_name(capsule)))


_dtrsv = _blas("dtrsv", _c, _c, _c, _i, _p, _i, _p, _i)
_dtrsm = _blas("dtrsm", _c, _c, _c, _c, _i, _i, ctypes.POINTER(ctypes.c_double), _p, _i, _p, _i)


def forward_solve(factor: np.ndarray, n: int, rhs: np.ndarray) -> np.ndarray:
    """Solve ``L v = b`` for each row b of ``rhs`` (M x n); L is ``factor[:n, :n]`` (lower, C order).

    Returns V with one solution per row (M x n). ``factor`` must be a C-contiguous float64 square
    buffer; only its lower triangle on the first ``n`` rows is read.
    """
    if factor.dtype != np.float64 or not factor.flags.c_contiguous or factor.shape[0] != factor.shape[1]:
        raise ValueError("factor must be a square C-contiguous float64 buffer")
    out = np.array(rhs, dtype=np.float64, order="C", copy=True)
    if out.ndim != 2 or out.shape[1] != n or n > factor.shape[0]:
        raise ValueError(f"rhs must be M x {n} with n <= {factor.shape[0]}, got {out.shape}")
    if n == 0 or out.shape[0] == 0:
        return out
    # In column-major terms the C buffer holds L^T (upper), so L v = b is "U, transposed".
    lda = ctypes.byref(ctypes.c_int(factor.shape[0]))
    size = ctypes.byref(ctypes.c_int(n))
    a, b = factor.ctypes.data, out.ctypes.data
    if out.shape[0] == 1:
        _dtrsv(b"U", b"T", b"N", size, a, lda, b, ctypes.byref(ctypes.c_int(1)))
    else:
        one = ctypes.byref(ctypes.c_double(1.0))
        _dtrsm(b"L", b"U", b"T", b"N", size, ctypes.byref(ctypes.c_int(out.shape[0])), one, a, lda, b, size)
    return out
