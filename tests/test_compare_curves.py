"""scripts/compare_curves.py: two runs' held-out evaluations side by side, bad input refused."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "compare_curves.py"


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True)


def write_eval(path: Path, rows):
    path.write_text("decisions,filter-0_success,filter-1_success\n" + "".join(f"{d},{a},{b}\n" for d, a, b in rows))
    return path


def test_table_lists_common_decisions_with_each_run_and_the_mean(tmp_path):
    a = write_eval(tmp_path / "a.csv", [(0, 0.0, 0.0), (25000, 0.5, 0.25), (50000, 1.0, 0.5)])
    b = write_eval(tmp_path / "b.csv", [(0, 0.0, 0.0), (25000, 0.25, 0.25)])
    out = run(f"fp32={a}", f"bf16={b}", "--out", tmp_path / "cmp.png")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert any(line.split()[0] == "25000" and "0.50 / 0.25 (0.38)" in line and "0.25 / 0.25 (0.25)" in line
               for line in lines)
    assert not any(line.split()[0] == "50000" for line in lines if line[:1].isspace() or line[:1].isdigit())
    assert "best 0.750 at 50,000" in out.stdout
    assert (tmp_path / "cmp.png").stat().st_size > 0


def test_missing_or_empty_csv_and_bad_argument_are_refused(tmp_path):
    assert "no evaluation CSV" in run(f"x={tmp_path / 'none.csv'}").stderr
    (tmp_path / "empty.csv").write_text("")
    assert "has no evaluations" in run(f"x={tmp_path / 'empty.csv'}").stderr
    assert "expected LABEL=PATH" in run("just-a-path.csv").stderr
