"""Can two independent chains of small kernels share the GPU at once? The question behind MT5's latency-bound
rollouts, whose four physics batches are independent chains of thousands of small kernels each.

    python tools/concurrency_probe.py [--width 1200] [--steps 2000] [--out FILE]

Each chain is a while loop of `steps` small matmul + tanh steps on a [width, 64] array: one kernel or two per
step and a device-to-host copy of the loop predicate per step, like MJX's solver loops. Timed (median of 5):
one chain; two chains in turn; two programs launched from two host threads; both chains in one program. Run
once per XLA flag set (XLA_FLAGS) in its own process, e.g. with XLA's command buffers capturing while loops
and its CONCURRENT scheduling; prints and writes one JSON line. Two chains at once take about the time of one
only where the device runs them side by side."""

import argparse
import json
import os
import threading
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--width", type=int, default=1200)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    import jax
    import jax.numpy as jnp

    def chain(x, w, steps):
        return jax.lax.fori_loop(0, steps, lambda i, x: jnp.tanh(x @ w) + 1e-3 * i, x)

    one = jax.jit(chain)
    both = jax.jit(lambda x, y, w, steps: (chain(x, w, steps), chain(y, w, steps)))
    keys = jax.random.split(jax.random.key(0), 3)
    x, y = (jax.random.normal(k, (args.width, 64)) for k in keys[:2])
    w = jax.random.normal(keys[2], (64, 64)) / 8
    steps = jnp.int32(args.steps)  # traced: a loop of unknown trip count, as the solver's

    def in_threads():
        threads = [threading.Thread(target=lambda a=a: one(a, w, steps).block_until_ready()) for a in (x, y)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    cases = {
        "one chain": lambda: one(x, w, steps).block_until_ready(),
        "two in turn": lambda: jax.block_until_ready((one(x, w, steps), one(y, w, steps))),
        "two threads": in_threads,
        "two in one program": lambda: jax.block_until_ready(both(x, y, w, steps)),
    }
    row = {"xla_flags": os.environ.get("XLA_FLAGS", ""), "device": str(jax.devices()[0]), **vars(args)}
    for name, f in cases.items():
        f()  # compile and warm up
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
        row[f"{name} ms"] = round(1e3 * sorted(times)[2], 2)
    row["two in one program / one chain"] = round(row["two in one program ms"] / row["one chain ms"], 2)
    row["two threads / one chain"] = round(row["two threads ms"] / row["one chain ms"], 2)
    print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
