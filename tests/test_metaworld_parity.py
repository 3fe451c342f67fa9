"""The full parity sweep against native metaworld (slow: `pytest -m slow`; CI skips it).

Every task, variations 0-4, a whole episode of the scripted expert: where the
expert succeeds natively it must succeed in MJX on at least 90% of the
variations (the Meta-World issue's bar), and a random-action replay must keep
the observation and the success flags close. The README's parity table is this
sweep's output (`python -m envs.metaworld.parity`).
"""

import pytest

from envs.metaworld import catalog
from envs.metaworld.parity import measure

pytestmark = pytest.mark.mjx  # needs Meta-World / MuJoCo MJX scenes, compile-heavy on CPU: `make test-fast` skips it

VARIATIONS = 5


@pytest.mark.slow
@pytest.mark.parametrize("task", list(catalog.TASKS))
def test_scripted_expert_succeeds_in_mjx_where_it_does_natively(task):
    r = measure(task, VARIATIONS)
    assert r.native_successes > 0, f"{task}: the expert never succeeds natively"
    assert r.mjx_successes_where_native >= 0.9 * r.native_successes, r
    assert r.reset_obs_err < 1e-3, r
    assert r.random_success_agree >= 0.95, r


@pytest.mark.parametrize(
    "options, message",
    [
        ("cholesky=qr", "cholesky='qr': expected one of auto, lapack, unrolled"),
        ("n_variations=3", "set by --variations"),
        ("foo=1", "no option 'foo'"),
    ],
)
def test_parity_cli_refuses_bad_env_options_before_building_anything(options, message, capsys):
    from envs.metaworld.parity import main

    assert main(["--tasks", "push", "--env-options", options]) == 2
    assert message in capsys.readouterr().err
