"""The `formation plan` command, run as a real child process."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.process  # every test runs formation as a child


def formation(*args):
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_plan_prints_a_table_and_the_cost():
    result = formation("plan", "--formation", "square", "--mode", "leader", "--seed", "1")
    assert result.returncode == 0, result.stderr
    assert "leader: robot" in result.stdout
    assert "total estimated cost" in result.stdout
    assert len([line for line in result.stdout.splitlines() if line.strip()[:1].isdigit()]) == 15


def test_plan_json_is_consistent(tmp_path):
    result = formation("plan", "--formation", "circle", "--vehicles", "9", "--json", "--seed", "2")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["vehicles"] == 9 and data["mode"] == "center"
    phase = data["phases"][-1]
    assert sorted(phase["slots"]) == list(range(9))
    start, goals = np.array(data["start"]), np.array(phase["goals"])
    assert data["estimated_cost"] == pytest.approx(((start - goals) ** 2).sum())


def test_plan_with_positions_file_and_plot(tmp_path):
    positions = tmp_path / "start.csv"
    rows = np.random.default_rng(0).uniform(0, 300, (6, 2))
    positions.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in rows))
    png = tmp_path / "plan.png"
    result = formation(
        "plan",
        "--formation",
        "triangle",
        "--positions",
        str(positions),
        "--plot",
        str(png),
        "--center",
        "900,900",
    )
    assert result.returncode == 0, result.stderr
    assert "phase: approach" in result.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--formation", "square", "--vehicles", "3"], "needs at least 4"),
        (["--area", "0"], "area must be a positive"),
        (["--mode", "leader", "--leader", "99"], "leader must be a robot index"),
        (["--positions", "/nonexistent/start.csv"], "cannot read"),
        (["--center", "1,nan"], "finite"),
        (["--formation", "hexagon"], "unknown shape 'hexagon': one of square"),
        (
            ["--formation", "circle", "--vehicles", "100000000"],
            "--vehicles 100000000: the largest swarm planned is 10000 vehicles",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(args, message):
    result = formation("plan", *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_positions_count_must_match(tmp_path):
    positions = tmp_path / "start.json"
    positions.write_text(json.dumps([[0, 0], [1, 5], [9, 3], [4, 4]]))
    result = formation("plan", "--positions", str(positions), "--vehicles", "5")
    assert result.returncode == 2 and "4 positions" in result.stderr
    wrong_shape = tmp_path / "bad.json"
    wrong_shape.write_text(json.dumps([[0, 0, 1], [1, 5, 2]]))
    result = formation("plan", "--positions", str(wrong_shape))
    assert result.returncode == 2 and "two coordinates" in result.stderr
    slots = tmp_path / "slots.json"
    slots.write_text(json.dumps([[0, 0], [10, 0], [0, 10]]))
    result = formation("plan", "--positions", str(positions), "--formation", str(slots))
    assert result.returncode == 2 and "3 slots but there are 4 vehicles" in result.stderr


def test_plan_and_simulate_take_the_tree():
    default = formation("plan", "--mode", "leader", "--json")
    chain = formation("plan", "--mode", "leader", "--tree", "paper", "--json")
    assert default.returncode == 0 and chain.returncode == 0, default.stderr + chain.stderr
    assert json.loads(default.stdout)["phases"][0]["tree"] == "star"
    assert json.loads(chain.stdout)["phases"][0]["tree"] == "paper"
    table = formation("plan", "--mode", "leader", "--tree", "paper")
    assert "paper tree" in table.stdout
    flown = {}
    for tree in ("star", "paper"):
        result = formation("simulate", "--mode", "leader", "--tree", tree, "--json")
        assert result.returncode == 0, result.stderr
        flown[tree] = json.loads(result.stdout)
    # Same plan, different references: the estimate is the same, the flight is not.
    assert flown["star"]["estimated_cost"] == flown["paper"]["estimated_cost"]
    assert flown["star"]["practical_cost"] < flown["paper"]["practical_cost"]


@pytest.mark.parametrize("command", ["plan", "simulate"])
def test_an_unknown_tree_exits_2_with_one_line(command):
    result = formation(command, "--mode", "leader", "--tree", "chain")
    assert result.returncode == 2
    assert "--tree: invalid choice: 'chain' (choose from 'star', 'paper')" in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_the_ground_station_refuses_the_batch_simulators_state_loss():
    result = formation("gcs", "--state-loss", "0.1")
    assert result.returncode == 2
    assert "unrecognized arguments: --state-loss 0.1" in result.stderr
    assert "Traceback" not in result.stderr
