"""scripts/compare_curves.py: runs' held-out evaluations and training episodes side by side, bad input refused."""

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


def test_training_episodes_are_binned_by_the_decision_count_at_their_end(tmp_path):
    train = tmp_path / "train.csv"
    rows = [(100, "violation", -50), (900, "success", 100), (1500, "success", 80), (1999, "timeout", 0)]
    train.write_text("decisions,episode,status,return\n" + "".join(f"{d},{i},{s},{r}\n" for i, (d, s, r) in enumerate(rows)))
    out = run(f"run={train}", "--bin", 1000, "--out", tmp_path / "t.png")
    assert out.returncode == 0, out.stderr
    table = {line.split()[0]: line.split()[1:] for line in out.stdout.splitlines() if line.strip()[:1].isdigit()}
    assert table == {"1000": ["2", "0.50", "25.0"], "2000": ["2", "0.50", "40.0"]}


def test_missing_or_empty_csv_and_bad_argument_are_refused(tmp_path):
    assert "no CSV at" in run(f"x={tmp_path / 'none.csv'}").stderr
    (tmp_path / "empty.csv").write_text("")
    assert "has no rows" in run(f"x={tmp_path / 'empty.csv'}").stderr
    (tmp_path / "other.csv").write_text("decisions,loss\n1,2\n")
    assert "neither an eval.csv" in run(f"x={tmp_path / 'other.csv'}").stderr
    assert "expected LABEL=PATH" in run("just-a-path.csv").stderr
