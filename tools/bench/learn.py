"""``lira-hw bench learn``: the cost of one LIRA tick against the novice's data size, and against GPflow.

A tick is what the teach node does at 5 Hz: encode both sensors, predict the novice and both
experts (both outputs), decide, update the novice (the human labels every tick, so every tick adds
a point or applies Eq. 3); with a risk (``learning.risk_horizon``), also the risk's part of its
costliest tick, an unasked takeover that teaches a full window at once. Beside it: the same three
predictions through GPflow's ``predict_y``, the posterior's largest difference to GPflow, and what
refactoring the Cholesky factor from scratch would cost instead of extending it by one row.
``--sweep`` instead reports the held-out reconstruction error of both autoencoders per latent size
(how the default sizes were chosen).
Experts are trained on synthetic demonstrations (``lira_hw.learning.synthetic``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np

from lira_hw.config import Config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--sizes``, ``--ticks``, ``--gpflow-calls``, ``--sweep`` (``--json`` comes from ``lira-hw bench``)."""
    parser.add_argument("--sizes", default="500,1000,2000,4000", help="novice data sizes, comma-separated")
    parser.add_argument("--ticks", type=int, default=200, help="timed ticks per size")
    parser.add_argument("--gpflow-calls", type=int, default=20, help="timed GPflow ticks per size")
    parser.add_argument("--demos", type=int, default=400, help="synthetic demonstrations per expert")
    parser.add_argument("--sweep", action="store_true", help="latent-size sweep of the autoencoders instead")


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the tick benchmark (or the sweep) and print a table, or one JSON object with ``--json``."""
    from rich.console import Console

    console = Console(stderr=True, quiet=args.json)
    if args.sweep:
        result = latent_sweep(config, args.demos * 5, console)
    else:
        sizes = [int(s) for s in args.sizes.split(",")]
        result = tick_bench(config, sizes, args.ticks, args.gpflow_calls, args.demos, console)
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0


def tick_bench(
    config: Config, sizes: list[int], ticks: int, gpflow_calls: int, demos: int, console: Any
) -> dict[str, Any]:
    """Per novice size: tick p50/p99, GPflow's tick, refactor vs extend; parity with GPflow."""
    from lira_hw.learning import synthetic
    from lira_hw.learning.policy import encode_views, make_novice, train_expert
    from lira_hw.learning.strategy import HumanInput, make_strategy

    config = config.with_overrides({"learning.max_points": max(sizes) + ticks + 20})
    rng = np.random.default_rng(int(config["learning"]["seed"]))
    pool = max(sizes) + ticks
    with console.status("synthetic demonstrations"):
        lidar, lidar_actions = synthetic.lidar_demos(pool, config, rng)
        camera, camera_actions = synthetic.camera_demos(pool, config, rng)
    with console.status("training the experts (autoencoders, GPflow fit)"):
        start = time.perf_counter()
        experts = [
            train_expert("lidar", lidar[:demos], lidar_actions[:demos], config),
            train_expert("camera", camera[:demos], camera_actions[:demos], config),
        ]
        train_s = time.perf_counter() - start
    novice = make_novice(experts, config)
    encode_views(novice.encoders, {"lidar": lidar[0], "camera": camera[0]})  # warm up torch
    latents = {
        "lidar": experts[0].encoders["lidar"].encode(lidar),
        "camera": experts[1].encoders["camera"].encode(camera),
    }
    X = np.hstack([latents["lidar"], latents["camera"]])
    Y = (lidar_actions + camera_actions) / 2 / novice.action_scale
    result: dict[str, Any] = {"train_experts_s": train_s, "expert_points": demos, "ticks": ticks}
    result["load_average_1min"] = os.getloadavg()[0]
    parity = 0.0
    for n in sizes:
        with console.status(f"novice with {n} points"):
            strategy = make_strategy("lira", experts, make_novice(experts, config), config)
            gp = strategy.novice.gp
            gp.reset(X[:n], Y[:n])
            for policy in (strategy.novice, *experts):
                if policy.doubt is not None:  # with doubts: each as full as it may be, half wrong
                    m = min(n, policy.doubt.gp.max_points)
                    inputs = np.hstack([latents[sensor][:m] for sensor in policy.sensors])
                    policy.doubt.gp.reset(inputs, (np.arange(m) % 2 == 1).astype(float)[:, None])
            times = []
            added, cpu_times = 0, []
            for i in range(ticks):
                # Even ticks: a scene like the data's. Odd ones: a LiDAR and a camera view that never
                # came together, which the novice is unsure of, so the tick adds a point.
                j = (n + i) % pool
                obs = {"lidar": lidar[j], "camera": camera[(j + 7 * i) % pool]}
                human = HumanInput(True, *(lidar_actions[j] if i % 2 else camera_actions[j]))
                start, cpu = time.perf_counter(), time.thread_time()
                decision = strategy.decide(obs, human)
                times.append(time.perf_counter() - start)
                cpu_times.append(time.thread_time() - cpu)
                added += "added" in decision.reason
            result[f"tick_p50_ms_{n}"] = 1e3 * float(np.percentile(times, 50))
            result[f"tick_p99_ms_{n}"] = 1e3 * float(np.percentile(times, 99))
            # CPU time of the tick's thread: what the tick costs, without the waits for a busy CPU.
            result[f"tick_cpu_p50_ms_{n}"] = 1e3 * float(np.percentile(cpu_times, 50))
            result[f"tick_cpu_p99_ms_{n}"] = 1e3 * float(np.percentile(cpu_times, 99))
            result[f"ticks_adding_{n}"] = added
            if strategy.risk is not None:  # the human labels every tick above: no takeover came
                takeovers = _risk_takeovers(strategy, lidar, camera, 20)
                result[f"risk_takeover_cpu_p50_ms_{n}"] = 1e3 * float(np.percentile(takeovers, 50))
                result[f"risk_takeover_cpu_max_ms_{n}"] = 1e3 * float(np.max(takeovers))
            gpflow_ms, error = _gpflow(strategy, lidar[:gpflow_calls], camera[:gpflow_calls], X[-50:])
            parity = max(parity, error)
            result[f"gpflow_tick_p50_ms_{n}"] = gpflow_ms
            result[f"gpflow_ratio_{n}"] = gpflow_ms / result[f"tick_p50_ms_{n}"]
            refactor, extend = _refactor_vs_extend(gp, X[n : n + 20], Y[n : n + 20])
            result[f"refactor_ms_{n}"], result[f"extend_ms_{n}"] = refactor, extend
        console.log(
            f"n={n}: tick p50 {result[f'tick_p50_ms_{n}']:.2f} ms, p99 {result[f'tick_p99_ms_{n}']:.2f} ms, "
            f"GPflow {gpflow_ms:.1f} ms"
        )
    result["parity_max_abs_err"] = parity
    return result


def _risk_takeovers(strategy: Any, lidar: np.ndarray, camera: np.ndarray, count: int) -> list[float]:
    """CPU seconds of the risk's costliest tick, ``count`` times: an unasked takeover after a full
    window of novice ticks, whose views all become outcomes at once (``learning.risk_horizon``)."""
    from lira_hw.learning.policy import encode_views

    risk, seconds = strategy.risk, []
    for k in range(count):
        for j in range(risk.window):
            i = (k * risk.window + j) % len(lidar)
            latents = encode_views(strategy.encoders, {"lidar": lidar[i], "camera": camera[i]})
            risk.tick("novice", latents, False, False)
        cpu = time.thread_time()
        risk.tick("human", None, True, False)
        seconds.append(time.thread_time() - cpu)
        risk.tick("novice", None, False, False)  # the person lets go
    return seconds


def _gpflow(strategy: Any, lidar: np.ndarray, camera: np.ndarray, probe: np.ndarray) -> tuple[float, float]:
    """p50 [ms] of a tick's three predictions through GPflow's predict_y, and the novice's parity error."""
    from lira_hw.learning.gp import to_gpflow
    from lira_hw.learning.policy import encode_views

    policies = [strategy.novice, *strategy.experts.values()]
    pairs = [(p, to_gpflow(part)) for p in policies for part in dict.fromkeys(_parts(p.gp))]
    for _, model in pairs:
        model.predict_y(probe[:1, : model.data[0].shape[1]])  # first call builds the graph
    times = []
    for v_lidar, v_camera in zip(lidar, camera, strict=True):
        start = time.perf_counter()
        latents = encode_views(strategy.encoders, {"lidar": v_lidar, "camera": v_camera})
        for policy, model in pairs:
            model.predict_y(policy.features(latents)[None])
        times.append(time.perf_counter() - start)
    ours = strategy.novice.gp.predict(probe)
    mean_model, variance_model = (to_gpflow(part) for part in _parts(strategy.novice.gp))
    f_mean, y_mean = (mean_model.predict_f(probe)[0].numpy(), mean_model.predict_y(probe)[0].numpy())
    f_var, y_var = (variance_model.predict_f(probe)[1].numpy(), variance_model.predict_y(probe)[1].numpy())
    error = max(
        np.abs(ours.mean - f_mean).max(),
        np.abs(ours.mean - y_mean).max(),
        np.abs(ours.var_f[:, None] - f_var).max(),
        np.abs(ours.var_y[:, None] - y_var).max(),
    )
    return 1e3 * float(np.median(times)), float(error)


def _parts(gp: Any) -> tuple[Any, Any]:
    """(the OnlineGP whose mean is read, the one whose variance is read): the same one twice, or the
    two of a ``TwoScaleGP``."""
    from lira_hw.learning.two_scale_gp import TwoScaleGP

    return (gp.mean_gp, gp.confidence_gp) if isinstance(gp, TwoScaleGP) else (gp, gp)


def _refactor_vs_extend(gp: Any, X: np.ndarray, Y: np.ndarray) -> tuple[float, float]:
    """Median [ms] to rebuild the factor of the current data from scratch, and to extend it by one
    of the points (X, Y) (including the solve a tick would already have done for its prediction)."""
    data = gp.inputs.copy(), gp.targets.copy()
    refactor = []
    for _ in range(3 if gp.n <= 2000 else 1):
        start = time.perf_counter()
        gp.reset(*data)
        refactor.append(time.perf_counter() - start)
    extend = []
    for x, y in zip(X, Y, strict=True):
        start = time.perf_counter()
        gp.add(x, y)
        extend.append(time.perf_counter() - start)
    return 1e3 * float(np.median(refactor)), 1e3 * float(np.median(extend))


def latent_sweep(config: Config, n: int, console: Any) -> dict[str, Any]:
    """Held-out reconstruction MSE of each autoencoder for latent sizes 2, 4, 8, 16 (and the mean)."""
    from lira_hw.learning import synthetic
    from lira_hw.learning.encoders import train_encoder

    rng = np.random.default_rng(int(config["learning"]["seed"]))
    result: dict[str, Any] = {"sweep_samples": n}
    for sensor, make in (("lidar", synthetic.lidar_demos), ("camera", synthetic.camera_demos)):
        views, _ = make(n, config, rng)
        train, held_out = views[: n * 4 // 5], views[n * 4 // 5 :]
        result[f"sweep_{sensor}_mean"] = float(np.mean((held_out - train.mean(axis=0)) ** 2))
        for latent in (2, 4, 8, 16):
            with console.status(f"{sensor} autoencoder, latent {latent}"):
                encoder = train_encoder(sensor, train, latent, seed=int(config["learning"]["seed"]))
            result[f"sweep_{sensor}_{latent}"] = encoder.reconstruction_error(held_out)
            result[f"sweep_{sensor}_{latent}_train_s"] = encoder.report.seconds if encoder.report else None
    return result


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table("measure", "value")
    for key, value in result.items():
        table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    Console().print(table)
