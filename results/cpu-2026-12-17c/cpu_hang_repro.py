# A hang on the 2-core CPU, jax 0.10.2 (2026-12-17): a jitted scan of random push-wall steps never returns. The cause
# (gdb, `thread apply all bt`): both threads of XLA's intra-op pool wait in lapack_spotrf_ffi -> jax::ParallelBatchMap ->
# BlockingCounter::Wait for batch chunks queued to that same pool. Here N is envs per goal variation (push-wall has 50):
# N=4 (200 envs) runs, N=10 (500) and N=20 (1000) hang with CHOLESKY=lapack; the default (auto: unrolled on the CPU) runs.
#   XLA_FLAGS="--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true" CHOLESKY=lapack \
#     python results/cpu-2026-12-17c/cpu_hang_repro.py push-wall 10 2 reward
# Dumps the Python stack and exits after 150 s.
import sys, time, faulthandler
faulthandler.dump_traceback_later(150, exit=True)
from envs import xla_flags; xla_flags.set_mjx_cpu_flags()
import jax, numpy as np
from envs import registry
from envs.wrappers import compose
name, n, steps, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
import os, dataclasses
from envs.metaworld import catalog
from envs.metaworld.sawyer import SawyerEnv
t = catalog.task(name)
if os.environ.get("LS"): t = dataclasses.replace(t, plan=dataclasses.replace(t.plan, ls_iterations=int(os.environ["LS"])))
batch = compose(SawyerEnv(t, n_variations=catalog.DEFAULT_VARIATIONS[name], cholesky=os.environ.get("CHOLESKY", "auto")), n, auto_reset=False)
@jax.jit
def run(state, key):
    def body(s, k):
        s = batch.step(s, jax.random.uniform(k, (batch.n_envs, 4), minval=-1, maxval=1))
        return s, (s.sim.data._impl.contact.dist < 0) if out == "active" else s.reward.mean()
    return jax.lax.scan(body, state, jax.random.split(key, steps))
g = jax.jit(lambda key: run(batch.reset(key), key)[1])
t=time.time(); f = g.lower(jax.random.PRNGKey(4)).compile(); print("compiled", time.time()-t, flush=True)
for i in range(3):
    t=time.time(); o = f(jax.random.PRNGKey(i)); np.asarray(o); print("ran", i, time.time()-t, flush=True)
