"""The vbi command's choices, ranges and defaults are the tables' (NODE_PARAMETERS, vbi_common/choices.py,
vbi.execution): checked against the values the tables hold, written out by hand."""

import argparse
from pathlib import Path

import pytest

from vbi.cli import build_parser
from vbi.commands.ros_tools import run_request


def _command(name: str) -> argparse.ArgumentParser:
    return build_parser()._subparsers._group_actions[0].choices[name]


def _option(command: str, dest: str) -> argparse.Action:
    return next(action for action in _command(command)._actions if action.dest == dest)


@pytest.mark.parametrize("command", ["simulate", "campaign", "run"])
def test_road_surfaces_are_the_vehicle_node_s_but_for_the_scenario_s(command):
    assert tuple(_option(command, "road").choices) == ("smooth", "rough")


def test_wait_for_subscribers_up_to_the_bridge_node_s_100():
    parse = _option("run", "wait_for_subscribers").type
    assert parse("100") == 100
    for text in ("101", "0"):
        with pytest.raises(argparse.ArgumentTypeError, match="must be 1 to 100"):
            parse(text)


@pytest.mark.parametrize("command", ["campaign", "dataset"])
def test_scheduler_timeout_defaults_to_10_s(command):
    assert _option(command, "scheduler_timeout_s").default == 10.0


def test_road_seed_defaults_to_none_the_scenario_s():
    assert _option("road", "seed").default is None


def test_vbi_run_passes_what_is_left_out_as_the_nodes_defaults():
    args = build_parser().parse_args(["run", "s.yaml", "--bag", "b.mcap"])
    request = run_request(args, ("vehicle",))
    assert (request.road, request.seed, request.window_steps) == ("scenario", -1, -1)
    args = build_parser().parse_args(["run", "s.yaml", "--bag", "b.mcap", "--road", "rough", "--seed", "3",
                                      "--window-steps", "0"])
    request = run_request(args, ("vehicle",))
    assert (request.road, request.seed, request.window_steps) == ("rough", 3, 0)
    assert request.scenario == Path("s.yaml").resolve()
