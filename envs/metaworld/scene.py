"""Meta-World scenes made MJX-ready: one documented collision surgery, then put_model.

The XML comes from the installed `metaworld` package (never copied here).
`mjx.put_model(impl="jax")` cannot load the stock scenes ((CYLINDER, BOX)
collisions are not implemented) and the ones it loads collide hundreds of
candidate pairs through high-vertex meshes. The surgery:

1. Every geom stops colliding by default (contype = conaffinity = 0); meshes
   stay as visuals.
2. Cylinders that must collide become boxes of the same extent
   (half-sizes r, r, h): box-box is MJX's cheapest supported pair with flat
   faces, so a puck still rests and slides flat (a capsule would roll).
3. Only explicit contact pairs collide: each gripper finger geom (pads and
   claws are boxes already) with each geom the task touches, plus the listed
   support pairs (a free object on the table). Each pair gets the mixed
   parameters MuJoCo would have used for the geom pair (max friction and
   condim, mean solref / solimp, max margin / gap).
4. Solver iterations are cut from 50 / 50 (Newton, line search) to the
   task's `iterations` / `ls_iterations`: with a handful of contacts Newton
   converges in a few iterations, and MJX unrolls every one. The line search
   runs 6 steps (10 before): under vmap every env computes all of them, and on
   all nine scenes the expert's first successes and the obs gaps to native are
   those of 10 but one success a step nearer native (push-wall), for a solver
   stage 0.67-0.98x as long (`python tools/diet_checks.py line-search TASK 64 5`;
   docs/metaworld.md, "Model surgery").
5. Optionally (`fold_finger_margin`), each finger box collides through a
   massless copy with its 1 mm margin folded into its size (margin 0; the
   original keeps the mass). MJX's box-box and capsule-box colliders make a
   contact only on penetration, where C MuJoCo makes it within the margin, so
   a pad riding 1e-5 to 1e-3 m off a handle pushes it natively but not in MJX.
   Folding makes both engines agree on when the pad touches (faucet-open: MJX's
   first success moves from 0-6 steps late to the native step); the price is
   the box's corners reaching up to 0.7 mm beyond the rounded margin natively.
6. Optionally (`hull_vertices`), a colliding mesh's convex hull is capped at that
   many vertices (MuJoCo's `maxhullvert`; MJX collides against MuJoCo's hull, and
   its capsule- / box-vs-convex cost grows with the hull's faces and edges).
7. Every pair's condim is capped at `max_condim` (3 by default: no torsional
   friction; the finger pads are condim 4). Under elliptic cones a condim-4
   contact is 4 constraint rows and a condim-3 one 3, and MJX solves every
   slot's rows whether or not it touches: drawer-close 200 -> 160 rows. On all
   nine scenes the scripted expert's first successes stay within a step of
   where they were (`python tools/diet_checks.py condim TASK 64 5`; the
   figures are in docs/metaworld.md, "Model surgery").
8. Optionally (`max_contacts`), MJX keeps only that many contact slots per
   condim group, the deepest (its `max_contact_points`). Every pair type has a
   fixed number of slots (box-box 4, capsule-box 2) and MJX solves the rows of
   all of them every step, touching or not; drawer-close's pairs allocate 32
   slots and at most 12 touch at once (`python tools/diet_checks.py
   contact-count TASK 10`). The caps (16 or 20 on seven scenes) sit above the
   most seen touching, and their parity figures are the uncapped ones or
   within a step (`contact-cap TASK 64 5`; docs/metaworld.md, "Model surgery").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

GRIPPER_GEOMS = ("rightclaw_it", "rightpad_geom", "leftclaw_it", "leftpad_geom")


@dataclass(frozen=True)
class CollisionPlan:
    """Which geoms keep colliding. Names are geom names, or `body:<name>` for a body's colliding geoms."""

    xml: str  # path relative to metaworld's v3 asset folder, e.g. "sawyer_xyz/sawyer_push_v3.xml"
    touched: tuple[str, ...]  # what the gripper may touch
    support: tuple[tuple[str, str], ...] = ()  # extra pairs, e.g. (("objGeom", "body:tablelink"),)
    iterations: int = 5
    ls_iterations: int = 6  # step 4: MJX's line search; its parity figures are those of 10
    fold_finger_margin: bool = False  # step 5 above
    hull_vertices: int | None = None  # step 6: cap on colliding meshes' hull vertices (None: MuJoCo's full hull)
    max_condim: int | None = 3  # step 7: cap on the pairs' condim (None: MuJoCo's mixed condim)
    max_contacts: int | None = None  # step 8: contact slots kept per condim group (None: every slot MJX allocates)


def union_plan(plans) -> CollisionPlan:
    """One plan colliding every pair any of `plans` collides (finger margin folded if any folds it).

    For tasks on one XML that should share a physics batch (the drawers: drawer-open's pairs are a
    subset of drawer-close's). The XML and solver / hull / condim settings must agree."""
    plans = tuple(plans)
    first = plans[0]
    same = ("xml", "iterations", "ls_iterations", "hull_vertices", "max_condim")
    for plan in plans[1:]:
        differ = [f for f in same if getattr(plan, f) != getattr(first, f)]
        if differ:
            raise ValueError(f"plans of {first.xml} and {plan.xml} differ in {', '.join(differ)}: no union")
    return dataclasses.replace(
        first,
        touched=tuple(dict.fromkeys(g for p in plans for g in p.touched)),
        support=tuple(dict.fromkeys(pair for p in plans for pair in p.support)),
        fold_finger_margin=any(p.fold_finger_margin for p in plans),
        max_contacts=None if any(p.max_contacts is None for p in plans) else max(p.max_contacts for p in plans),
    )


def xml_path(relative: str) -> str:
    from metaworld.asset_path_utils import full_V3_path_for

    return full_V3_path_for(relative)


def load_native(plan: CollisionPlan) -> mujoco.MjModel:
    """The stock scene, as native metaworld builds it."""
    return mujoco.MjModel.from_xml_path(xml_path(plan.xml))


def _resolve(spec: mujoco.MjSpec, name: str, colliding: set[str]) -> list:
    """Geoms named by `name` (a geom name or body:<body>); the body form keeps only colliding geoms.

    `colliding` holds geom names: MjSpec hands out new Python wrappers on every
    access, so object identities are not stable keys.
    """
    if name.startswith("body:"):
        body = name.split(":", 1)[1]
        found = [g for g in spec.geoms if g.parent.name == body and g.name in colliding]
    else:
        found = [g for g in spec.geoms if g.name == name]
    if not found:
        raise ValueError(f"collision plan names {name!r}, which the scene does not have")
    return found


def _name(geom, fallback: str) -> str:
    if not geom.name:
        geom.name = fallback
    return geom.name


def _folded_collider(geom):
    """A massless copy of box `geom` with its margin folded into its size (step 5), on the same body.

    The original keeps its mass (metaworld's claws take theirs from their
    size), so the arm's dynamics are unchanged; only the copy collides.
    """
    margin = float(geom.margin)
    return geom.parent.add_geom(
        name=f"{geom.name}_folded",
        type=geom.type,
        size=list(np.asarray(geom.size) + margin),
        pos=list(geom.pos),
        quat=list(geom.quat),
        mass=0.0,
        margin=0.0,
        gap=float(geom.gap),
        friction=list(geom.friction),
        condim=int(geom.condim),
        solref=list(geom.solref),
        solimp=list(geom.solimp),
        contype=0,
        conaffinity=0,
        rgba=[0.0, 0.0, 0.0, 0.0],
    )


def _add_pair(spec: mujoco.MjSpec, a, b, max_condim: int | None = None) -> None:
    fa, fb = np.asarray(a.friction), np.asarray(b.friction)
    f = np.maximum(fa, fb)
    condim = max(a.condim, b.condim)
    spec.add_pair(
        geomname1=a.name,
        geomname2=b.name,
        condim=condim if max_condim is None else min(condim, max_condim),
        friction=[f[0], f[0], f[1], f[2], f[2]],
        solref=list((np.asarray(a.solref) + np.asarray(b.solref)) / 2),
        solimp=list((np.asarray(a.solimp) + np.asarray(b.solimp)) / 2),
        margin=max(a.margin, b.margin),
        gap=max(a.gap, b.gap),
    )


def make_mjx_ready(plan: CollisionPlan) -> mujoco.MjModel:
    """The surgery above, applied to the plan's stock scene; returns the compiled MjModel."""
    spec = mujoco.MjSpec.from_file(xml_path(plan.xml))
    for i, g in enumerate(spec.geoms):
        _name(g, f"geom{i}")
    colliding = {g.name for g in spec.geoms if g.contype or g.conaffinity}
    gripper = [g for n in GRIPPER_GEOMS for g in _resolve(spec, n, colliding)]
    touched = [g for n in plan.touched for g in _resolve(spec, n, colliding)]
    support = [
        (a, b) for na, nb in plan.support for a in _resolve(spec, na, colliding) for b in _resolve(spec, nb, colliding)
    ]
    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0
    if plan.fold_finger_margin:
        gripper = [_folded_collider(f) for f in gripper]
    for g in {g.name: g for g in touched + [x for pair in support for x in pair]}.values():
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and plan.hull_vertices:
            spec.mesh(g.meshname).maxhullvert = plan.hull_vertices
        if g.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            r, h = g.size[0], g.size[1]
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = [r, r, h]
    for f in gripper:
        for t in touched:
            _add_pair(spec, f, t, plan.max_condim)
    for a, b in support:
        _add_pair(spec, a, b, plan.max_condim)
    spec.option.iterations = plan.iterations
    spec.option.ls_iterations = plan.ls_iterations
    if plan.max_contacts:
        spec.add_numeric(name="max_contact_points", data=[plan.max_contacts])  # read by MJX's collision driver
    return spec.compile()


@dataclass(frozen=True)
class Census:
    contacts: int  # contacts found at the reset state
    constraint_rows: int  # efc rows at the reset state
    mjx_contact_slots: int  # contacts MJX allocates for every step (0 if put_model fails)
    mjx_constraint_rows: int  # constraint rows MJX solves every step, touching or not (0 if put_model fails)
    mjx_error: str  # why put_model failed, if it did


def census(model: mujoco.MjModel) -> Census:
    """Contacts and constraint rows of a scene in its initial state, natively and as MJX would allocate."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        from mujoco import mjx

        mjx_data = mjx.make_data(mjx.put_model(model, impl="jax"), impl="jax")
        slots, rows, error = int(mjx_data.contact.dist.shape[0]), int(mjx_data._impl.efc_J.shape[0]), ""
    except Exception as e:  # NotImplementedError for unsupported pairs
        slots, rows, error = 0, 0, f"{type(e).__name__}: {e}"
    return Census(int(data.ncon), int(data.nefc), slots, rows, error)
