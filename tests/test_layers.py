"""The layers hold: the algorithm core (ate_jax) sees the env contract, not the env families or the CLIs.

Every `ate_jax/*.py` is parsed with `ast` (so imports inside functions count too) and its imports of
project packages may only be `ate_jax.*`, `envs.base`, `envs.registry` and `envs.wrappers`: never
`experiments`, never an env family (`envs.metaworld`, `envs.point_mass`, `envs.navigation`).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT = {"ate_jax", "envs", "experiments", "tools", "tests"}  # the repository's own top-level packages
ALLOWED_ENVS = {"envs.base", "envs.registry", "envs.wrappers"}
CORE_FILES = sorted((ROOT / "ate_jax").glob("*.py"))


def imported_modules(tree: ast.AST, package: str) -> list[tuple[int, str]]:
    """(line, module) of every import in the tree, at any depth (inside functions too). `from a.b import c`
    names `a.b`; `from p import c` with p a top-level project package names `p.c` (c may be a module:
    `from envs import registry` is envs.registry). Relative imports are resolved against `package`."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            out += [(node.lineno, f"{base}.{alias.name}" if base in PROJECT else base) for alias in node.names]
    return out


def allowed(module: str) -> bool:
    top = module.split(".")[0]
    if top not in PROJECT or top == "ate_jax":
        return True
    if top == "envs":
        return any(module == m or module.startswith(m + ".") for m in ALLOWED_ENVS)
    return False  # experiments, tools, tests


def test_core_files_are_found():
    names = {p.name for p in CORE_FILES}
    assert {"train.py", "rollout.py", "config.py", "evaluate.py"} <= names


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.name)
def test_core_imports_only_the_env_contract(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    bad = [f"{path.name}:{line}: {module}" for line, module in imported_modules(tree, "ate_jax") if not allowed(module)]
    assert not bad, "ate_jax imports outside its layer:\n" + "\n".join(bad)


def test_the_check_catches_family_and_cli_imports():
    source = (
        "from envs import registry\n"
        "from envs.wrappers import compose\n"
        "def f():\n"
        "    from envs.metaworld import catalog\n"
        "    import experiments.train\n"
        "    from envs import point_mass\n"
        "    from . import config\n"
    )
    found = {m: allowed(m) for _, m in imported_modules(ast.parse(source), "ate_jax")}
    assert found == {
        "envs.registry": True,
        "envs.wrappers": True,
        "envs.metaworld": False,
        "experiments.train": False,
        "envs.point_mass": False,
        "ate_jax.config": True,
    }


def test_build_env_takes_the_variant_resolve_gives():
    """envs.registry.build_env reads the config's fields (envs imports nothing of ate_jax): its variant
    is the one `ate_jax.config.resolve` gives."""
    from ate_jax import config as cfg
    from envs import registry

    for reference_mode in (False, True):
        for variant in ("paper", "reference"):
            config = cfg.Config(env="pointmass", env_variant=variant, reference_mode=reference_mode)
            assert registry.build_env(config).variant == cfg.resolve(config).env_variant
    assert (
        registry.build_env(cfg.Config(env="pointmass", env_options="variant=paper", reference_mode=True)).variant
        == "paper"
    )


def test_the_registry_names_each_env_s_paper_table():
    from ate_jax import config as cfg
    from envs import registry
    from envs.metaworld import catalog

    assert {name: registry.paper_table(name) for name in ("pointmass", "navigation", "mt5")} == {
        "pointmass": "pointmass",
        "navigation": "navigation",
        "mt5": "mt5",
    }
    assert {registry.paper_table(name) for name in catalog.TASKS} == {"mt5"}
    assert registry.paper_table("no-such-env") is None
    assert all(cfg.has_preset(name) for name in registry.env_names())
    assert not cfg.has_preset("no-such-env")
