"""The command line: listing, one-line errors with exit status 2, and the run outputs."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splinecas import cli
from splinecas.cli import main
from splinecas.metrics import TRAJECTORY_COLUMNS, read_trajectory_csv
from splinecas.scenario import builtin_scenario_names, load_scenario
from splinecas.simulation import ReplanRecord, SimulationResult

GOOD = """\
format: 1
name: cli-test
description: Two intruders for the CLI tests
duration_s: 60
aircraft: aerosonde
ownship:
  position_m: [0, 10, 1000]
  speed_mps: 30
  heading_deg: 0
reference:
  kind: line
  start_m: [0, 10, 1000]
  heading_deg: 0
  speed_mps: 30
obstacles:
  - id: intruder1
    center_m: [2000, 10, 1000]
    speed_mps: 18
    heading_deg: 180
    radius_m: 200
  - id: intruder2
    center_m: [1500, -300, 1000]
    radius_m: 100
    appears_s: 20
"""

BAD = {
    # case: (text replacement (old, new) or whole text, a substring the message must contain)
    "unknown-key": (("duration_s: 60", "duration_s: 60\ncolour: red"), "colour"),
    "wrong-type": (("  speed_mps: 30\n  heading_deg: 0\nreference",
                    "  speed_mps: fast\n  heading_deg: 0\nreference"), "ownship.speed_mps"),
    "nan": (("    radius_m: 200", "    radius_m: .nan"), "obstacles[0].radius_m"),
    "negative-radius": (("    radius_m: 200", "    radius_m: -5"), "obstacles[0].radius_m"),
    "ownship-inside": (("center_m: [2000, 10, 1000]", "center_m: [50, 10, 1000]"),
                       "obstacles[0]"),
    "missing-section": (("ownship:\n  position_m: [0, 10, 1000]\n  speed_mps: 30\n"
                         "  heading_deg: 0\n", ""), "ownship"),
    "broken-yaml": (("name: cli-test", "name: [cli-test"), "bad.yaml"),
}


def bad_file(tmp_path: Path, case: str) -> Path:
    (old, new), _ = BAD[case]
    assert old in GOOD
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD.replace(old, new, 1), encoding="utf-8")
    return path


def assert_one_line_error(capsys, status: int, must_contain: str) -> str:
    captured = capsys.readouterr()
    assert status == 2
    assert "Traceback" not in captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("splinecas: error: ")
    assert must_contain in lines[0]
    assert captured.out == ""
    return lines[0]


def test_scenarios_lists_every_builtin(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = builtin_scenario_names()
    assert len(names) >= 2 and len(out) == len(names)
    for name, line in zip(names, out, strict=True):
        assert line.split()[0] == name
        assert line.endswith(" ".join(load_scenario(name).description.split()))


@pytest.mark.parametrize("case", sorted(BAD))
def test_run_bad_file_is_one_line_and_status_2(tmp_path, capsys, monkeypatch, case):
    monkeypatch.setattr(cli, "simulate", _must_not_run)
    path = bad_file(tmp_path, case)
    line = assert_one_line_error(capsys, main(["run", str(path)]), BAD[case][1])
    assert str(path) in line or path.name in line


def test_run_missing_file_and_unknown_builtin(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "simulate", _must_not_run)
    missing = tmp_path / "nope.yaml"
    assert_one_line_error(capsys, main(["run", str(missing)]), "nope.yaml")
    line = assert_one_line_error(capsys, main(["run", "no-such-scenario"]), "no-such-scenario")
    assert "paper-b" in line          # the message lists the built-ins


def test_real_exit_status_through_python_m(tmp_path):
    path = bad_file(tmp_path, "negative-radius")
    done = subprocess.run([sys.executable, "-m", "splinecas", "run", str(path)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert len(done.stderr.splitlines()) == 1
    assert "obstacles[0].radius_m" in done.stderr
    assert not (tmp_path / "out").exists()


def test_usage_errors_return_2(capsys):
    assert main(["run", "--bogus"]) == 2
    assert main(["frobnicate"]) == 2
    assert main([]) == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "Traceback" not in err
    assert main(["--version"]) == 0
    assert main(["run", "--help"]) == 0
    assert "--no-plots" in capsys.readouterr().out


@pytest.mark.parametrize(("command", "option"), [("campaign", "--scenarios"),
                                                 ("compare", "--methods"),
                                                 ("bench", "--json"), ("replay", "OUT_DIR")])
def test_every_subcommand_is_wired(capsys, command, option):
    assert main([command, "--help"]) == 0
    assert option in capsys.readouterr().out


def _must_not_run(*args, **kwargs):
    raise AssertionError("simulate must not run for a bad scenario")


def fake_result(scenario) -> SimulationResult:
    """A straight flight with a 250 m sidestep, built by hand (no closed loop)."""
    t = np.arange(0.0, scenario.duration_s + 1e-9, 0.2)
    x = 30.0 * t
    y = 10.0 + 250.0 * np.exp(-(((t - 41.67) / 20.0) ** 2))
    vy = np.gradient(y, t)
    state = np.column_stack([x, y, np.full_like(t, 1000.0), np.zeros_like(t),
                             np.arctan2(vy, 30.0), np.hypot(30.0, vy)])
    inputs = np.tile([0.1, 13.4, 1.02], (t.size, 1))
    inputs[100, 0] = np.radians(31.0)
    replans = tuple(ReplanRecord(float(tr), 1.5 + tr / 100, "optimal", 2.0, "c0", 12,
                                 "initial" if tr == 0 else "periodic")
                    for tr in np.arange(0.0, scenario.duration_s, 10.0))
    return SimulationResult(scenario, t, state, inputs, replans)


@pytest.fixture
def fake_simulate(monkeypatch):
    calls = []

    def fake(scenario, *, progress=None):
        calls.append(scenario)
        for f in (0.0, 0.25, 0.5, 1.0):
            if progress is not None:
                progress(f)
        return fake_result(scenario)

    monkeypatch.setattr("splinecas.cli.simulate", fake)
    monkeypatch.setattr("splinecas.kernels.load_long_lived", lambda *parts: None)
    return calls


def test_run_writes_outputs_and_summary(tmp_path, capsys, fake_simulate):
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    out = tmp_path / "results"
    assert main(["run", str(scenario_file), "--out", str(out)]) == 0
    assert [s.name for s in fake_simulate] == ["cli-test"]
    captured = capsys.readouterr()
    assert captured.err == ""                       # not a terminal: no progress line

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["format"] == 1 and metrics["scenario"] == "cli-test"
    assert [o["id"] for o in metrics["obstacles"]] == ["intruder1", "intruder2"]
    assert [e["limit"] for e in metrics["limits"]["exceeded"]] == ["bank_deg"]
    table = read_trajectory_csv(out / "trajectory.csv")
    assert tuple(table) == TRAJECTORY_COLUMNS and table["t_s"][-1] == pytest.approx(60.0)
    assert (out / "trajectory.csv").read_text().splitlines()[0] == ",".join(TRAJECTORY_COLUMNS)
    for png in ("trajectory.png", "time-histories.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    summary = captured.out
    first = metrics["obstacles"][0]
    assert "intruder1" in summary and "intruder2" in summary
    assert f"{first['min_distance_m']:.1f} m" in summary
    assert f"t = {first['time_of_min_s']:.1f} s" in summary and "zone 200.0 m" in summary
    assert f"min clearance {metrics['min_clearance_m']:.1f} m" in summary
    assert "violations 0" in summary
    assert f"max cross-track {metrics['path']['max_cross_track_m']:.1f} m" in summary
    assert "final along-track lag" in summary
    assert f"replans: {metrics['replans']['count']}" in summary
    assert f"p50 {metrics['replans']['solve_ms_p50']:.2f}" in summary
    assert "bank_deg worst 31" in summary
    assert str(out) in summary and "metrics.json" in summary


def test_run_default_scenario_and_out_dir_no_plots(tmp_path, capsys, monkeypatch,
                                                   fake_simulate):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--no-plots"]) == 0
    assert [s.name for s in fake_simulate] == ["paper-b"]
    out = tmp_path / "out" / "paper-b"
    import splinecas.metrics

    expected = ["metrics.json", "replay.json", "trajectory.csv"]
    if hasattr(splinecas.metrics, "write_run_files"):      # the world model's data files
        expected.append("obstacles.csv")
    assert sorted(p.name for p in out.iterdir()) == sorted(expected)
    assert "paper-b" in capsys.readouterr().out


def test_out_is_checked_before_the_run(tmp_path, capsys, monkeypatch):
    """--out at a file, or below one, fails at once with status 2: nothing is simulated."""
    monkeypatch.setattr(cli, "simulate", _must_not_run)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    line = assert_one_line_error(capsys, main(["run", "paper-b", "--out", str(blocker)]),
                                 "exists and is not a folder")
    assert str(blocker) in line
    assert_one_line_error(capsys, main(["run", "paper-b", "--out", str(blocker / "sub")]),
                          "cannot create the folder")
    assert blocker.read_text() == "not a directory"


def test_run_reports_outputs_that_cannot_be_written(tmp_path, capsys, fake_simulate):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").mkdir()                    # a folder where the file must go
    status = main(["run", "paper-b", "--out", str(out), "--no-plots"])
    captured = capsys.readouterr()
    assert status == 1
    assert len(captured.err.splitlines()) == 1 and "cannot write" in captured.err


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_only_on_a_terminal():
    tty = _Terminal()
    progress = cli._Progress("splinecas: simulating x", tty)
    for f in (0.0, 0.004, 0.5, 0.5, 1.0):
        progress(f)
    progress.close()
    text = tty.getvalue()
    assert text.count("\r") == 3                    # 0 %, 50 %, 100 %: repeats are skipped
    assert "100%" in text and text.endswith("\n")
    pipe = io.StringIO()
    quiet = cli._Progress("x", pipe)
    quiet(0.5)
    quiet.close()
    assert pipe.getvalue() == ""


def violating_result(scenario) -> SimulationResult:
    """A straight flight through intruder1 (no avoidance)."""
    t = np.arange(0.0, scenario.duration_s + 1e-9, 0.2)
    state = np.column_stack([30.0 * t, np.full_like(t, 10.0), np.full_like(t, 1000.0),
                             0 * t, 0 * t, np.full_like(t, 30.0)])
    return SimulationResult(scenario, t, state, np.tile([0.0, 13.4, 1.0], (t.size, 1)))


@pytest.mark.parametrize("flag, status", [([], 0), (["--fail-on-violation"], 3)])
def test_fail_on_violation_exits_3_after_writing(tmp_path, capsys, monkeypatch, flag, status):
    monkeypatch.setattr(cli, "simulate", lambda sc, progress=None: violating_result(sc))
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    out = tmp_path / "o"
    assert main(["run", str(scenario_file), "--out", str(out), "--no-plots", *flag]) == status
    captured = capsys.readouterr()
    assert "VIOLATED" in captured.out                  # the summary is printed either way
    assert json.loads((out / "metrics.json").read_text())["violations"] >= 1
    if status:
        assert "--fail-on-violation" in captured.err and len(captured.err.splitlines()) == 1


def test_fail_on_violation_is_0_when_clear(tmp_path, capsys, fake_simulate):
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    assert main(["run", str(scenario_file), "--out", str(tmp_path / "o"), "--no-plots",
                 "--fail-on-violation"]) == 0


def test_format_dpi_html_and_replay(tmp_path, capsys, fake_simulate):
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    out = tmp_path / "o"
    assert main(["run", str(scenario_file), "--out", str(out), "--format", "svg",
                 "--html"]) == 0
    names = sorted(p.name for p in out.iterdir() if p.name != "obstacles.csv")
    assert names == ["metrics.json", "replay.html", "replay.json", "separation-inputs.svg",
                     "time-histories.svg", "trajectory.csv", "trajectory.svg"]
    assert "replay.html" in capsys.readouterr().out
    first = (out / "replay.html").read_text()
    (out / "replay.html").unlink()
    assert main(["replay", str(out)]) == 0
    assert str(out / "replay.html") in capsys.readouterr().out
    again = (out / "replay.html").read_text()
    # the folder gives the same page (up to the CSV's 6 decimals)
    assert abs(len(again) - len(first)) < 100
    for key in ("t", "aircraft"):
        assert np.allclose(_payload(again)[key], _payload(first)[key], atol=0.11)
    assert main(["run", str(scenario_file), "--out", str(tmp_path / "p"), "--dpi", "55"]) == 0
    data = (tmp_path / "p" / "trajectory.png").read_bytes()
    assert int.from_bytes(data[16:20], "big") == pytest.approx(12 * 55, abs=2)


def _payload(page: str) -> dict:
    start = page.index('id="replay-data">') + len('id="replay-data">')
    return json.loads(page[start:page.index("</script>", start)])


def test_bad_figure_options_are_usage_errors(capsys, monkeypatch):
    monkeypatch.setattr(cli, "simulate", _must_not_run)
    assert main(["run", "--format", "jpeg"]) == 2
    assert main(["run", "--dpi", "0"]) == 2
    assert main(["run", "--dpi", "lots"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and "dots per inch" in err and "Traceback" not in err


def test_replay_of_a_folder_without_a_run_is_one_line(tmp_path, capsys):
    assert_one_line_error(capsys, main(["replay", str(tmp_path)]), "trajectory.csv")
    assert_one_line_error(capsys, main(["replay", str(tmp_path / "none")]), "not a folder")


INFEASIBLE = GOOD.replace("center_m: [2000, 10, 1000]\n    speed_mps: 18",
                          "center_m: [700, 10, 1000]\n    speed_mps: 60").replace(
                          "radius_m: 200", "radius_m: 450")


def test_infeasible_start_warns_on_stderr_and_still_runs(tmp_path, capsys, fake_simulate):
    assert "speed_mps: 60" in INFEASIBLE
    path = tmp_path / "hopeless.yaml"
    path.write_text(INFEASIBLE, encoding="utf-8")
    (warning,) = cli.infeasibility_warnings(load_scenario(path))
    assert "intruder1" in warning and "27" in warning
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("splinecas: warning: ")
    assert [s.name for s in fake_simulate] == ["cli-test"]


def test_a_reference_beyond_the_aircraft_in_the_wind_warns_and_still_runs(tmp_path, capsys,
                                                                         fake_simulate):
    path = tmp_path / "headwind.yaml"
    path.write_text(GOOD + "wind:\n  velocity_mps: [-6, 0, 0]\n", encoding="utf-8")
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"splinecas: warning: {path}: reference.speed_mps: ")
    assert "airspeed of 36 m/s" in err[0] and "fall behind" in err[0]
    assert len(fake_simulate) == 1


def test_infeasibility_check_is_quiet_on_solvable_encounters():
    for name in builtin_scenario_names():
        assert cli.infeasibility_warnings(load_scenario(name)) == [], name
    # the same fast intruder, but 3 km away: there is time to turn away
    far = INFEASIBLE.replace("center_m: [700, 10, 1000]", "center_m: [3000, 10, 1000]")
    assert cli.infeasibility_warnings(load_scenario_text(far)) == []


def load_scenario_text(text: str):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.yaml"
        path.write_text(text, encoding="utf-8")
        return load_scenario(path)


def test_progress_waits_for_a_long_run():
    tty = _Terminal()
    progress = cli._Progress("x", tty, delay_s=60.0)
    for f in (0.0, 0.5, 1.0):
        progress(f)
    progress.close()
    assert tty.getvalue() == ""


def test_without_plotly_figures_still_work_and_html_fails_first(tmp_path, capsys, monkeypatch,
                                                                fake_simulate):
    """The core install (no plotly): run writes every figure and replay.json; --html and
    replay stop at once with a one-line hint, before flying."""
    monkeypatch.setitem(sys.modules, "plotly", None)          # import plotly -> ImportError
    out = tmp_path / "core"
    assert main(["run", "paper-b", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "replay.json" in names and "separation-inputs.png" in names
    capsys.readouterr()
    fake_simulate.clear()
    line = assert_one_line_error(capsys, main(["run", "paper-b", "--out", str(out), "--html"]),
                                 "splinecas[viz]")
    assert "--html" in line and fake_simulate == []
    assert_one_line_error(capsys, main(["replay", str(out)]), "plotly")


def test_summary_says_when_replans_raised(tmp_path, capsys, fake_simulate):
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    out = tmp_path / "results"
    assert main(["run", str(scenario_file), "--out", str(out), "--no-plots"]) == 0
    assert "planner errors" not in capsys.readouterr().out      # none raised: no line
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["replans"]["errors"] = 2
    text = cli.format_summary(metrics, out, [out / "metrics.json"])
    assert "planner errors: 2 replans raised and kept the plan being flown" in text


def test_run_loads_the_kernels_and_freezes_the_heap_before_it_flies(tmp_path, monkeypatch):
    order = []
    monkeypatch.setattr("splinecas.kernels.load_long_lived", lambda *parts: order.append("load"))

    def fake(scenario, *, progress=None):
        order.append("fly")
        return fake_result(scenario)

    monkeypatch.setattr("splinecas.cli.simulate", fake)
    scenario_file = tmp_path / "good.yaml"
    scenario_file.write_text(GOOD, encoding="utf-8")
    assert main(["run", str(scenario_file), "--out", str(tmp_path / "o"), "--no-plots"]) == 0
    assert order == ["load", "fly"]


def test_a_reader_that_leaves_the_pipe_ends_the_command_quietly(monkeypatch, capsys):
    def gone(args):
        raise BrokenPipeError(32, "Broken pipe")

    parser = cli.build_parser(["scenarios"])
    real_parse = parser.parse_args

    def parse(argv):
        args = real_parse(argv)
        args.func = gone
        return args

    monkeypatch.setattr(parser, "parse_args", parse)
    monkeypatch.setattr(cli, "build_parser", lambda argv: parser)
    assert main(["scenarios"]) == 0
    assert "Traceback" not in capsys.readouterr().err


def test_a_json_scenario_with_a_byte_order_mark_loads(tmp_path):
    import json

    import yaml

    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(yaml.safe_load(GOOD)).encode())
    assert load_scenario(path).name == "cli-test"


def test_the_default_output_folder_keeps_a_name_of_any_script_and_no_path():
    assert cli._safe_dir_name("paper-b") == "paper-b"
    assert cli._safe_dir_name("東京") == "東京" != cli._safe_dir_name("大阪")
    assert cli._safe_dir_name("Begegnung-Überflug 東京 ✈") == "Begegnung-Überflug_東京"
    for name in ("../etc", "a/b", "a\\b", ".hidden"):
        assert "/" not in cli._safe_dir_name(name) and not cli._safe_dir_name(name).startswith(".")
