import subprocess
import sys

import pytest


def test_python_dash_m_tpgp_lists_the_commands():
    out = subprocess.run([sys.executable, "-m", "tpgp", "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in ("reshelve", "demo2d", "bench2d", "bench-pbdlib", "scene"):
        assert name in out.stdout


def test_unknown_command_is_an_argparse_error():
    out = subprocess.run([sys.executable, "-m", "tpgp", "no-such-command"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2
    assert "invalid choice" in out.stderr


def test_bad_input_ends_a_command_with_one_line_and_exit_code_2(tmp_path, capsys, monkeypatch):
    from tpgp.cli import main

    assert main(["reshelve", "--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "tpgp reshelve: --jobs 0: pass 1 or more" in capsys.readouterr().err
    assert main(["demo2d", "--out", str(tmp_path), "--set", "n_inducing=0"]) == 2
    assert capsys.readouterr().err.strip() == "tpgp demo2d: error: n_inducing = 0; use at least 2 inducing points"
    # TPGP_TRACEBACK=1 lets the typed error through, traceback and all
    from skills.errors import SkillError

    monkeypatch.setenv("TPGP_TRACEBACK", "1")
    with pytest.raises(SkillError, match="n_inducing = 0"):
        main(["demo2d", "--out", str(tmp_path), "--set", "n_inducing=0"])
