"""The one-off contact-diet measurements quoted in docs/metaworld.md ("Model surgery"), envs/metaworld/scene.py and
the task docstrings, kept runnable (their full A/B tables are in the git history of BENCHMARKS.md, before 08b31f0).

    python tools/diet_checks.py post-step push 64 30     # trailing mjx.forward vs kinematics: obs / reward diff, time ratio
    python tools/diet_checks.py contact-count drawer-close 10  # active contact slots per condim group: 500 random + 500 expert steps x 10 variations
    python tools/diet_checks.py coffee-pusher 64          # coffee-button: stand-in pusher vs the 64-vertex-hull mesh, stage times
    python tools/diet_checks.py condim drawer-close 64 5  # mixed condim vs pairs at condim <= 3: rows, mjx.step / solver ms, parity
    python tools/diet_checks.py handle-arms drawer-close 64 0  # fingers x whole U handle vs the bar alone: slots, rows, ms
    python tools/diet_checks.py window-pairs window-open 64 0  # fingers / gripper base x all 3 handle capsules vs those touched
    python tools/diet_checks.py drawer-union drawer-open 64 5  # drawer-open under its own plan vs drawer-close's
    python tools/diet_checks.py line-search drawer-close 64 5  # line-search iterations 10 / 6 (LS_ITERATION_CHOICES=10,6,4): ms, parity
    python tools/diet_checks.py contact-cap drawer-close 64 5  # all contact slots vs the deepest 12 / 8 (MAX_CONTACT_CHOICES=0,12,8)
    python tools/diet_checks.py cholesky 15 64,1024      # LAPACK vs unrolled Cholesky factor + solve of n x n SPD, per batch size
                                                          # (0 variations: no parity; run one check at a time, the timings share the cores)

On the CPU, prefix XLA_FLAGS="--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
(the figures quoted were made so; full-optimisation MJX compiles take 15+ minutes per scene there).
"""

import dataclasses
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from envs import xla_flags  # noqa: E402

xla_flags.set_mjx_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


def post_step(name: str, n: int, steps: int) -> dict:
    """The Sawyer step with a full mjx.forward after the substeps (as before) against kinematics (now)."""
    from mujoco import mjx

    from envs import registry
    from envs.metaworld import sawyer
    from envs.wrappers import compose

    def compiled(post):
        batch = compose(registry.make(name), n, auto_reset=False)

        def run(key):
            def body(s, k):
                s = batch.step(s, jax.random.uniform(k, (batch.n_envs, 4), minval=-1, maxval=1))
                return s, (s.obs, s.reward)

            return jax.lax.scan(body, batch.reset(key), jax.random.split(key, steps))[1]

        sawyer.post_step_positions = post  # read when the step is traced, i.e. in lower() below
        return jax.jit(run).lower(jax.random.PRNGKey(0)).compile()

    fns = {"forward": compiled(mjx.forward), "kinematics": compiled(sawyer.post_step_positions)}
    out, secs = {}, {}
    for k, f in fns.items():
        jax.block_until_ready(f(jax.random.PRNGKey(1)))
        t0 = time.perf_counter()
        out[k] = jax.block_until_ready(f(jax.random.PRNGKey(2)))
        secs[k] = time.perf_counter() - t0
    return {
        "env": name,
        "n_envs": n,
        "steps": steps,
        "max_obs_diff": float(jnp.abs(out["forward"][0] - out["kinematics"][0]).max()),
        "max_reward_diff": float(jnp.abs(out["forward"][1] - out["kinematics"][1]).max()),
        "speedup": secs["forward"] / secs["kinematics"],
    }


def coffee_pusher(n: int) -> list[dict]:
    """Stage times of coffee-button with its stand-in pusher (PLAN) and with the gripper-base mesh at 64 hull vertices."""
    from envs.metaworld import profile
    from envs.metaworld.sawyer import SawyerEnv
    from envs.metaworld.tasks import coffee_button as cb

    rows = []
    for label, plan in (
        ("stand-in (PLAN)", cb.PLAN),
        ("mesh, hull 64", dataclasses.replace(cb.GRIPPER_BASE_PLAN, hull_vertices=64)),
    ):
        r = profile.stage_times(SawyerEnv(cb.CoffeeButton(plan=plan)), n)
        rows.append({"plan": label, **{k: round(v, 2) for k, v in r.items() if k.endswith("_ms")}})
    return rows


def compare_plans(name: str, variants: dict, n: int, variations: int, rounds: int = 7) -> list[dict]:
    """The task's collision plan under each of `variants` (label -> function of the task's plan to a plan).

    Per plan: MJX constraint rows, ms per mjx.step and per solver stage (all compiled first, then timed in
    alternating rounds so machine noise hits each alike; medians), and, for `variations` > 0, parity. The
    second and later rows give their mjx.step speedup over the first."""
    from mujoco import mjx

    from envs.metaworld import catalog, parity, profile
    from envs.metaworld.sawyer import SawyerEnv

    stock = catalog.task

    def task_with(variant):
        def task(task_name):
            t = stock(task_name)
            return dataclasses.replace(t, plan=variant(t.plan)) if task_name == name else t

        return task

    timed = {}
    with jax.numpy_rank_promotion("allow"):
        for label, variant in variants.items():
            env = SawyerEnv(task_with(variant)(name))
            model, data = env.mjx_model, profile.live_data(env, n)
            stages = profile._stage_fns(model)
            before_solver = data
            for stage in profile.STAGES[: profile.STAGES.index("solver")]:
                before_solver = jax.jit(jax.vmap(stages[stage]))(before_solver)
            step = jax.jit(jax.vmap(lambda x, model=model: mjx.step(model, x))).lower(data).compile()
            solver = jax.jit(jax.vmap(stages["solver"])).lower(before_solver).compile()
            timed[label] = {
                "slots": int(data.contact.dist.shape[-1]),
                "rows": int(data._impl.efc_J.shape[-2]),
                "step": (step, data),
                "solver": (solver, before_solver),
                "step_ms": [],
                "solver_ms": [],
            }
        for _ in range(rounds):
            for t in timed.values():
                for what in ("step", "solver"):
                    t[f"{what}_ms"].append(profile._median_ms(*t[what], repeats=3))
    rows = []
    for label, variant in variants.items():
        t = timed[label]
        rows.append(
            {
                "plan": label,
                "n_envs": n,
                "contact_slots": t["slots"],
                "constraint_rows": t["rows"],
                "step_ms": round(statistics.median(t["step_ms"]), 2),
                "solver_ms": round(statistics.median(t["solver_ms"]), 2),
            }
        )
        if variations:
            catalog.task = task_with(variant)  # parity builds its env through catalog
            try:
                fit = parity.measure(name, variations=variations)
            finally:
                catalog.task = stock
            rows[-1].update(
                native_first_success=fit.native_first_success,
                mjx_first_success=fit.mjx_first_success,
                random_obs_err=fit.random_obs_err,
                expert_obs_err=fit.expert_obs_err,
            )
    for row in rows[1:]:
        row["step_speedup"] = round(rows[0]["step_ms"] / row["step_ms"], 3)
    return rows


def capped_condim(name: str, n: int, variations: int) -> list[dict]:
    """The task's plan with MuJoCo's mixed condim and with every pair at condim <= 3 (scene step 7)."""
    return compare_plans(
        name,
        {
            "mixed condim": lambda plan: dataclasses.replace(plan, max_condim=None),
            "condim <= 3": lambda plan: dataclasses.replace(plan, max_condim=3),
        },
        n,
        variations,
    )


def handle_arms(name: str, n: int, variations: int) -> list[dict]:
    """A drawer task's fingers colliding with the whole U handle (as before) against the bar alone (now)."""
    from envs.metaworld.tasks import drawer

    def whole_handle(plan):
        return dataclasses.replace(
            plan, touched=drawer.HANDLE_GEOMS + tuple(g for g in plan.touched if g not in drawer.HANDLE_GEOMS)
        )

    return compare_plans(name, {"arms + bar": whole_handle, "bar only": lambda plan: plan}, n, variations)


def window_pairs(name: str, n: int, variations: int) -> list[dict]:
    """A window task's fingers and gripper base each colliding with all three handle capsules (as before)
    against only the capsules each touches natively (now)."""
    from envs.metaworld.tasks import window

    def whole_handle(plan):
        support = tuple((window._GRIPPER_BASE, h) for h in window._HANDLE) + window._STOPS
        return dataclasses.replace(plan, touched=window._HANDLE, support=support)

    return compare_plans(name, {"whole handle": whole_handle, "touched only": lambda plan: plan}, n, variations)


def drawer_union(name: str, n: int, variations: int) -> list[dict]:
    """drawer-open under its own plan against drawer-close's (the union of both drawers' pairs, plus the
    folded finger margin): what one shared drawer physics batch would cost drawer-open, and its parity."""
    from envs.metaworld.tasks import drawer

    return compare_plans(
        name,
        {"own plan": lambda plan: plan, "drawer-close's plan": lambda plan: drawer.DrawerClose().plan},
        n,
        variations,
    )


def _field_choices(
    name: str, n: int, variations: int, field: str, variable: str, default: str, zero_is_none: bool = False
) -> list[dict]:
    """compare_plans over the task's plan with `field` set to each of the comma-separated ints in the env
    variable `variable` (else `default`); with `zero_is_none`, 0 stands for None (the field's "no cap")."""
    choices = [int(k) for k in os.environ.get(variable, default).split(",")]
    value = (lambda k: k or None) if zero_is_none else (lambda k: k)
    return compare_plans(
        name,
        {f"{field} {k or 'none'}": (lambda plan, k=k: dataclasses.replace(plan, **{field: value(k)})) for k in choices},
        n,
        variations,
    )


def line_search(name: str, n: int, variations: int) -> list[dict]:
    """The task's plan with 10 line-search iterations (as before) against 6 (LS_ITERATION_CHOICES, or what
    the plan has): under vmap MJX computes every line-search iteration for every env (a converged one's
    are no-op selects), so they cost whether needed or not."""
    return _field_choices(name, n, variations, "ls_iterations", "LS_ITERATION_CHOICES", "10,6")


def _active_by_condim(dims: np.ndarray, active: np.ndarray) -> dict:
    """Per condim group of contact slots: how many are active ([..., slots] mask), at most and at the 99.9th percentile."""
    out = {}
    for dim in sorted(set(dims.tolist())):
        n = active[..., dims == dim].sum(-1)
        counts = np.bincount(n.ravel())
        out[f"condim {dim}"] = {
            "slots": int((dims == dim).sum()),
            "max": int(n.max()),
            "p99.9": float(np.percentile(n, 99.9)),
            "share": {
                int(k): round(float(c) / n.size, 5) for k, c in enumerate(counts) if c
            },  # active count -> share of samples
        }
    return out


def contact_count(name: str, variations: int, random_steps: int = 500) -> dict:
    """How many of the scene's MJX contact slots are active (dist below the included margin: MJX's test for
    a contact's rows) after each env step of the parity run on `variations` variations: `random_steps`
    steps of uniform random actions, then the scripted expert's episode. The slots MJX allocates but never
    fills are rows the solver carries for nothing (scene step 8, `max_contacts`)."""
    from envs.metaworld import parity

    def record(phase, state):  # host copies, compared in numpy
        nonlocal dims
        c = state.sim.data._impl.contact
        dims = np.asarray(c.dim)  # static (one condim per slot), the same every step
        seen[phase].append(np.asarray(c.dist) < np.asarray(c.includemargin))

    seen, dims = {"random": [], "expert": []}, None
    parity.measure(name, variations=variations, random_steps=random_steps, on_step=record)
    return {
        "env": name,
        "variations": variations,
        "random_steps": random_steps,
        **{k: _active_by_condim(dims, np.stack(v)) for k, v in seen.items()},
    }


def contact_cap(name: str, n: int, variations: int) -> list[dict]:
    """The task's plan with every contact slot MJX allocates against only the deepest k per condim group
    (scene step 8; MAX_CONTACT_CHOICES, default 0,12,8; 0: no cap): fewer slots, fewer solver rows, and parity
    says whether a dropped slot was ever one that touched."""
    return _field_choices(name, n, variations, "max_contacts", "MAX_CONTACT_CHOICES", "0,12,8", zero_is_none=True)


def cholesky_micro(n: int, batches: list[int], calls: int = 50) -> list[dict]:
    """us per factor + solve of a batch of random n x n SPD matrices (vmapped, as MJX's step has them):
    jax.scipy.linalg's LAPACK calls against envs.metaworld.cholesky's unrolled ones, with their max error."""
    from envs.metaworld import cholesky

    kinds = {"lapack": jax.scipy.linalg, "unrolled": cholesky}
    rng = np.random.default_rng(0)
    rows = []
    for batch in batches:
        a = rng.normal(size=(batch, n, n)).astype(np.float32)
        a = a @ a.transpose(0, 2, 1) + n * np.eye(n, dtype=np.float32)
        b = rng.normal(size=(batch, n)).astype(np.float32)
        want = np.linalg.solve(a.astype(np.float64), b[..., None].astype(np.float64))[..., 0]
        row = {"n": n, "batch": batch}
        for kind, module in kinds.items():
            solve = jax.vmap(lambda x, y, m=module: m.cho_solve(m.cho_factor(x), y))
            # `calls` dependent solves in one program, so that dispatch does not dominate
            many = (
                jax.jit(lambda x, y, f=solve: jax.lax.fori_loop(0, calls, lambda _, c: f(x, c + 1e-3 * y), y))
                .lower(a, b)
                .compile()
            )
            jax.block_until_ready(many(a, b))
            t0 = time.perf_counter()
            jax.block_until_ready(many(a, b))
            row[f"{kind}_us"] = 1e6 * (time.perf_counter() - t0) / calls
            row[f"{kind}_max_err"] = float(np.abs(np.asarray(jax.jit(solve)(a, b)) - want).max())
        row["speedup"] = row["lapack_us"] / row["unrolled_us"]
        rows.append(row)
    return rows


PLAN_CHECKS = {  # compare_plans checks
    "condim": capped_condim,
    "handle-arms": handle_arms,
    "window-pairs": window_pairs,
    "drawer-union": drawer_union,
    "line-search": line_search,
    "contact-cap": contact_cap,
}

if __name__ == "__main__":
    what, *rest = sys.argv[1:]
    if what == "post-step":
        print(json.dumps(post_step(rest[0], int(rest[1]), int(rest[2]))))
    elif what == "contact-count":  # TASK VARIATIONS
        print(json.dumps(contact_count(rest[0], int(rest[1]))))
    elif what == "coffee-pusher":
        print(json.dumps(coffee_pusher(int(rest[0]))))
    elif what == "cholesky":  # N BATCHES
        print(json.dumps(cholesky_micro(int(rest[0]), [int(b) for b in rest[1].split(",")])))
    elif what in PLAN_CHECKS:  # TASK N_ENVS VARIATIONS
        print(json.dumps(PLAN_CHECKS[what](rest[0], int(rest[1]), int(rest[2]))))
    else:
        sys.exit(
            f"unknown check {what!r}: expected post-step, contact-count, coffee-pusher, cholesky or one of {', '.join(PLAN_CHECKS)}"
        )
