"""The package built with colcon (colcon-core, colcon-ros) in a workspace of the test's own, and a run of the
installed executables (what ``ros2 run vbi <node>`` executes) with the installed params file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from test.conftest import ROOT
from test.test_ros_user_path import assert_complete, run_by_hand

PACKAGE_FILES = ("setup.py", "setup.cfg", "package.xml", "resource", "msg_config", "launch", "vbi", "vbi_common",
                 "bridge_sim", "vehicle_sim")


def test_colcon_build_installs_a_package_whose_nodes_record_a_complete_log(ros_environment, tmp_path):
    source = tmp_path / "ws" / "src" / "vbi"
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        (source / name).symlink_to(ROOT / name)
    colcon = Path(sys.executable).with_name("colcon")
    built = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=tmp_path / "ws", capture_output=True,
                           text=True, timeout=300, env={**ros_environment, "PATH": f"{colcon.parent}:/usr/bin:/bin"})
    assert built.returncode == 0, built.stdout + built.stderr
    install = tmp_path / "ws" / "install"
    share = install / "vbi" / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "vbi").is_file()
    assert ({p.name for p in (share / "vbi" / "msg_config").iterdir()}
            >= {p.name for p in (ROOT / "msg_config").iterdir()})
    assert (share / "vbi" / "launch" / "vbi_run.launch.py").is_file() and (share / "vbi" / "package.xml").is_file()
    executables = install / "vbi" / "lib" / "vbi"
    assert {"bridge_node", "vehicle_node", "recorder_node", "replay_node"} <= {p.name for p in executables.iterdir()}

    def command(node: str) -> list[str]:
        """The installed executable, in the environment install/setup.sh sets up."""
        return ["bash", "-c", f'. "{install}/setup.sh" && exec "{executables / node}" "$@"', node]

    run_dir = tmp_path / "elsewhere"  # neither the source tree nor the workspace
    run_dir.mkdir()
    logs = run_by_hand(command, {**ros_environment, "PYTHONPATH": ""}, tmp_path, cwd=run_dir,
                       params=str(share / "vbi" / "msg_config" / "vbi_nodes.params.yaml"),
                       scenario=str(share / "vbi" / "msg_config" / "paper_three_span.yaml"))
    assert_complete(tmp_path)
    imported = subprocess.run(["bash", "-c",
                               f'. "{install}/setup.sh" && "{sys.executable}" -c "import vbi.ros.recorder_node '
                               'as m; print(m.__file__)"'], capture_output=True, text=True, cwd=run_dir,
                               env={**ros_environment, "PYTHONPATH": ""})
    assert imported.stdout.startswith(f"{install}/vbi/lib/python"), imported  # the installed code, not the checkout
    every_package = subprocess.run(["bash", "-c", f'. "{install}/setup.sh" && "{sys.executable}" -c "import '
                                    'vbi.commands.dataset, vbi.study.run as m; print(m.__file__)"'],
                                   capture_output=True, text=True, cwd=run_dir,
                                   env={**ros_environment, "PYTHONPATH": ""})
    assert every_package.stdout.startswith(f"{install}/vbi/lib/python"), every_package  # the subpackages installed
    assert "waiting for the recorder's subscriptions" in logs["bridge_node"]
