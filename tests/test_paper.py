"""experiments.paper: which experiments run, and paper.md collected from their folders."""

import pytest

from experiments import paper


def test_envs_and_protocols_pick_the_experiments_mt5_paper_being_its_gpu_preset():
    pick = lambda argv: [e.name for e in paper.parse_args(argv)[0].experiments]
    assert pick([]) == [
        "pointmass-paper",
        "pointmass-dense-paper",
        "navigation-paper",
        "pointmass-sparse-tuned",
        "pointmass-dense-tuned",
        "navigation-tuned",
    ]
    assert pick(["--envs", "navigation", "--protocols", "tuned"]) == ["navigation-tuned"]
    assert pick(["--envs", "mt5", "--protocols", "paper"]) == ["mt5-paper"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--protocols", "matched"], "unknown protocol 'matched'"),
        (["--envs", "nowhere"], "unknown env 'nowhere'"),
        (["--seeds", "1"], "at least 2 seeds"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    assert paper.main(argv + ["--collect"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err


def test_collect_gathers_each_experiments_tables_and_figures(tmp_path):
    done = tmp_path / "navigation-tuned"
    done.mkdir()
    (done / "comparison.md").write_text("# TE-PPO against ATE-PPO\n\n## Return\n\n| a |\n|---|\n")
    (done / "discovery.png").write_bytes(b"png")
    assert paper.main(["--envs", "navigation", "--out", str(tmp_path), "--collect"]) == 0
    text = (tmp_path / "paper.md").read_text()
    assert "## navigation, tuned protocol\n\n### TE-PPO against ATE-PPO\n\n#### Return" in text
    assert "![navigation-tuned discovery.png](navigation-tuned/discovery.png)" in text
    assert "## navigation, paper protocol\n\nNot run yet" in text  # its folder is missing
