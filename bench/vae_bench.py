"""Benchmarks of both VAEs: training throughput and planner-style decode latency. Prints one JSON object.

  python bench/vae_bench.py --model autoregressive [--dataset artifacts/dataset.h5] [--vae artifacts/vae-ar.h5]
  python bench/vae_bench.py --model spline ...

Training throughput: the real jitted training step (thesis sizes unless --set overrides), timed over
``--train-reps`` calls after one compile call. AR: one call = one epoch of ``--batches`` updates of
batch 1024 x 8 sub-slices; reported as training slices/s (162-step slices), windows/s (sub-slices) and
updates/s. Spline: one call = ``train.chunk`` iterations of batch 16 x 76 latent steps.
Decode latency: jit(vmap(decode)) of 250 samples (AR: 5 latents = 2 s; spline: a 6 s horizon), the
median of ``--decode-reps`` calls after compilation, with block_until_ready. Without --dataset a
synthetic dataset (tests/synthetic.py) is used; without --vae freshly initialised parameters (the
latency does not depend on the weights).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _dataset(path: str | None) -> str:
    if path:
        return path
    from tests.synthetic import write_synthetic_dataset

    return str(write_synthetic_dataset(Path(tempfile.mkdtemp()) / "synthetic.h5", num=12, T=750))


def _time(fn, reps: int) -> list[float]:
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def bench_ar(args: argparse.Namespace) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from stages import config
    from stages.vae import ar_model as M
    from stages.vae import ar_train as T
    from stages.vae.ar_latent import ArLatentModel
    from stages.vae.data import load_split
    from stages.vae.evaluation import local_abs, start_at

    cfg = config.resolve(T.default_config(), sets=args.set)
    data = load_split(_dataset(args.dataset), "train", cfg["data"]["num_trajectories"], min_length=T.slice_length(cfg))
    pairs = T.valid_starts(data, T.slice_length(cfg))
    B, nb = cfg["train"]["batch_size"], args.batches
    norm = T.make_norm(data)
    params = M.init_params(cfg["model"], jax.random.PRNGKey(0))
    opt = T.make_optimizer(cfg, nb)
    opt_state = opt.init(params)
    epoch = T.make_epoch_fn(cfg, norm, jnp.asarray(data.ctx), opt)
    rng = np.random.default_rng(0)
    idx = jnp.asarray(pairs[rng.integers(0, len(pairs), nb * B)].reshape(nb, B, 2))
    state = [params, opt_state]

    def call() -> None:
        p, o, terms = epoch(state[0], state[1], idx, jnp.float32(0.5), jax.random.PRNGKey(1))
        jax.block_until_ready(terms)
        state[0], state[1] = p, o

    t_compile = _time(call, 1)[0]
    ts = _time(call, args.train_reps)
    sec = float(np.median(ts))
    result = {
        "train": {"batch_size": B, "rollouts": cfg["train"]["rollouts"], "updates_per_call": nb,
                  "first_call_s": t_compile, "call_s_median": sec, "updates_per_s": nb / sec,
                  "slices_per_s": nb * B / sec, "windows_per_s": nb * B * cfg["train"]["rollouts"] / sec,
                  "epoch_s_for_100_traj_750_steps": (100 * (750 - T.slice_length(cfg)) // B) / (nb / sec)}
    }
    if args.vae:
        from stages.vae import load_latent_model

        model = load_latent_model(args.vae)
    else:
        model = ArLatentModel(params, norm, cfg["model"])
    rel = data.rel[0, : data.lengths[0]]
    start = start_at(local_abs(rel, data.dt), 10, data.dt)
    H = 5 * model.steps_per_latent
    z = jax.random.normal(jax.random.PRNGKey(2), (args.samples, model.param_dim(H)))
    dec = jax.jit(jax.vmap(lambda zz: model.decode(zz, start, H).abs.base_pos))
    t0 = time.perf_counter()
    jax.block_until_ready(dec(z))
    t_c = time.perf_counter() - t0
    ts = _time(lambda: jax.block_until_ready(dec(z)), args.decode_reps)
    grad = jax.jit(jax.vmap(jax.grad(lambda zz: jnp.sum(model.decode(zz, start, H).abs.base_pos[-1, :2] ** 2))))
    jax.block_until_ready(grad(z))
    tg = _time(lambda: jax.block_until_ready(grad(z)), args.decode_reps)
    result["decode"] = {"samples": args.samples, "latents": 5, "steps": H, "compile_s": t_c,
                        "latency_ms_median": 1e3 * float(np.median(ts)), "latency_ms_min": 1e3 * float(np.min(ts)),
                        "grad_latency_ms_median": 1e3 * float(np.median(tg))}
    return result


def bench_spline(args: argparse.Namespace) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax

    from stages import config
    from stages.vae import spline_model as SM
    from stages.vae import spline_train as T
    from stages.vae.data import load_split
    from stages.vae.evaluation import local_abs, start_at
    from stages.vae.spline_latent import SplineLatentModel

    cfg = config.resolve(T.default_config(), sets=args.set)
    data = load_split(_dataset(args.dataset), "train", cfg["data"]["num_trajectories"], min_length=cfg["train"]["slice_steps"])
    norm = T.make_norm(data)
    params = SM.init_params(cfg["model"], jax.random.PRNGKey(0))
    opt = optax.adam(cfg["train"]["lr"])
    chunk = T.make_chunk_fn(cfg, norm, data, opt)
    state = [params, opt.init(params)]

    def call() -> None:
        p, o, terms = chunk(state[0], state[1], jnp.int32(0), jax.random.PRNGKey(1))
        jax.block_until_ready(terms)
        state[0], state[1] = p, o

    t_compile = _time(call, 1)[0]
    ts = _time(call, args.train_reps)
    sec = float(np.median(ts))
    n_it = cfg["train"]["chunk"]
    result = {
        "train": {"batch_size": cfg["train"]["batch_size"], "iterations_per_call": n_it, "first_call_s": t_compile,
                  "call_s_median": sec, "iterations_per_s": n_it / sec,
                  "slices_per_s": n_it * cfg["train"]["batch_size"] / sec,
                  "windows_per_s": n_it * cfg["train"]["batch_size"] * T.train_latent_steps(cfg) / sec,
                  "s_for_14000_iterations": 14000 / (n_it / sec)}
    }
    if args.vae:
        from stages.vae import load_latent_model

        model = load_latent_model(args.vae)
    else:
        stats = {"dphase_mean": -0.2, "dphase_std": 0.05, "logr_mean": 0.0, "logr_std": 0.3}
        model = SplineLatentModel(params, norm, cfg["model"], stats)
    rel = data.rel[0, : data.lengths[0]]
    start = start_at(local_abs(rel, data.dt), 10, data.dt)
    H = int(round(6.0 / model.dt))
    out = {}
    for filtered in (True, False):
        m = model.with_filter(filtered)
        z = 0.5 * jax.random.normal(jax.random.PRNGKey(2), (args.samples, m.param_dim(H)))
        dec = jax.jit(jax.vmap(lambda zz, m=m: m.decode(zz, start, H).abs.base_pos))
        t0 = time.perf_counter()
        jax.block_until_ready(dec(z))
        t_c = time.perf_counter() - t0
        ts = _time(lambda dec=dec, z=z: jax.block_until_ready(dec(z)), args.decode_reps)
        out["filtered" if filtered else "first_step"] = {"compile_s": t_c, "latency_ms_median": 1e3 * float(np.median(ts)),
                                                          "latency_ms_min": 1e3 * float(np.min(ts))}
    result["decode"] = {"samples": args.samples, "horizon_steps": H, "param_dim": model.param_dim(H), **out}
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=["autoregressive", "spline"], required=True)
    ap.add_argument("--dataset", default=None)
    ap.add_argument("--vae", default=None)
    ap.add_argument("--set", action="append", default=[], help="config override, e.g. train.batch_size=256")
    ap.add_argument("--batches", type=int, default=4, help="AR: updates per timed call")
    ap.add_argument("--train-reps", type=int, default=3)
    ap.add_argument("--decode-reps", type=int, default=20)
    ap.add_argument("--samples", type=int, default=250)
    args = ap.parse_args()
    import jax

    res = bench_ar(args) if args.model == "autoregressive" else bench_spline(args)
    res = {"model": args.model, "device": str(jax.devices()[0]), "backend": jax.default_backend(), **res}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
