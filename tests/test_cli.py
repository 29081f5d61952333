import subprocess
import sys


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
