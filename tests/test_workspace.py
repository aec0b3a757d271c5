"""The workspace as users meet it: four ament_python packages, executables where `ros2 run` looks."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("herd_sim", "herd_planner", "herd_baselines", "herd_policy")


def test_colcon_sees_four_ament_python_packages():
    colcon = shutil.which("colcon")
    assert colcon, "colcon is installed by `make setup`"
    out = subprocess.run([colcon, "list", "--base-paths", str(ROOT / "src")], capture_output=True, text=True,
                         check=True).stdout
    kinds = dict(line.split("\t")[0::2] for line in out.strip().splitlines())
    assert kinds == {p: "(ros.ament_python)" for p in PACKAGES}


@pytest.mark.parametrize("package", PACKAGES)
def test_packages_are_in_the_ament_index_with_their_config(package):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix(package))
    share = Path(get_package_share_directory(package))
    assert (share / "package.xml").is_file()
    assert prefix.is_dir()


def executables(package):
    """What `ros2 run <package> <exe>` can start: executable files in <prefix>/lib/<package>."""
    from ament_index_python.packages import get_package_prefix

    libdir = Path(get_package_prefix(package)) / "lib" / package
    return {p.name for p in libdir.iterdir() if p.is_file() and os.access(p, os.X_OK)} if libdir.is_dir() else set()


def declared_console_scripts(package):
    text = (ROOT / "src" / package / "setup.py").read_text()
    block = text[text.index("CONSOLE_SCRIPTS = [") : text.index("]", text.index("CONSOLE_SCRIPTS = ["))]
    return {line.split("=")[0].strip().strip('"') for line in block.splitlines()[1:] if "=" in line}


@pytest.mark.parametrize("package", PACKAGES)
def test_every_declared_executable_resolves_like_ros2_run(package):
    declared = declared_console_scripts(package)
    assert declared <= executables(package), f"missing from lib/{package}: {declared - executables(package)}"


def test_sim_config_is_installed_to_share():
    from ament_index_python.packages import get_package_share_directory

    from herd_sim.params import SimConfig, load_config

    cfg = Path(get_package_share_directory("herd_sim")) / "config" / "sim.yaml"
    assert load_config(cfg) == SimConfig()


# Dependencies point one way: herd_sim <- herd_planner <- herd_baselines, herd_policy; the two
# controller packages sit side by side, and controllers are found by name (entry points).
NOT_NAMED_IN = {
    "herd_sim": ("herd_baselines", "herd_policy"),  # (its bring-up starts the planner node by name)
    "herd_planner": ("herd_baselines", "herd_policy"),
    "herd_baselines": ("herd_policy",),
    "herd_policy": ("herd_baselines",),
}


@pytest.mark.parametrize("package", PACKAGES)
def test_no_package_names_one_above_or_beside_it(package):
    offenders = []
    for path in sorted((ROOT / "src" / package).rglob("*")):
        if path.suffix not in (".py", ".md", ".xml", ".yaml", ".cfg") or "__pycache__" in path.parts:
            continue
        text = path.read_text(errors="replace")
        offenders += [f"{path.relative_to(ROOT)}: {name}" for name in NOT_NAMED_IN[package] if name in text]
    assert not offenders, "\n".join(offenders)


def test_no_controller_name_table_outside_the_entry_points():
    """bringup and the launch file list the installed controllers; neither maps names to packages."""
    for rel in ("src/herd_sim/herd_sim/bringup.py", "src/herd_sim/launch/herd.launch.py", "src/herd_sim/herd_sim/evaluate.py"):
        text = (ROOT / rel).read_text()
        assert "CONTROLLERS" not in text and '"simple_rule"' not in text and '"policy"' not in text, rel
