"""``splinecas campaign`` and ``compare``: wrong arguments and damaged folders are one line
with exit 2 (or one error row), refused before anything is flown or written."""

from __future__ import annotations

import argparse
import http.server
import json
import os
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from splinecas.campaign import runner
from splinecas.campaign.cli import add_parser
from splinecas.campaign.cli import run as cli_run


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["campaign", *argv])


def _one_error(capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    err = capsys.readouterr().err
    assert err.startswith("splinecas: error: ") and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


@contextmanager
def _server(kind: str) -> Iterator[int]:
    """A local server that is not a Dask scheduler: a web server, or one that sends bytes."""
    if kind == "http":
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _QuietHandler)
        thread = threading.Thread(target=httpd.serve_forever, daemon=True)
        thread.start()
        try:
            yield httpd.server_address[1]
        finally:
            httpd.shutdown()
            httpd.server_close()
        return
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    listener.settimeout(0.2)
    stop = threading.Event()

    def serve() -> None:
        conns = []
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: text/html\r\n\r\n" + b"\xff" * 64)
            conns.append(conn)
        for conn in conns:
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield listener.getsockname()[1]
    finally:
        stop.set()
        thread.join(5)
        listener.close()


# --------------------------------------------------------------------------------------------
# --scheduler

@pytest.mark.parametrize("kind", ["http", "bytes"])
def test_a_scheduler_address_that_is_not_a_scheduler_ends_in_bounded_time(
        kind, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT_S", 2.0)
    out = tmp_path / "c"
    with _server(kind) as port:
        start = time.monotonic()
        code = cli_run(_parse(["--n", "4", "--out", str(out), "--quiet",
                               "--scheduler", f"tcp://127.0.0.1:{port}"]))
        elapsed = time.monotonic() - start
    assert code == 2
    _one_error(capsys, "--scheduler: ", f"127.0.0.1:{port}")
    assert elapsed < 20.0
    assert not out.exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786x", "no-such-scheduler.json",
                                     "tcp://127.0.0.1"])
def test_a_bad_scheduler_names_the_option_and_leaves_the_folder_unclaimed(
        address, tmp_path, capsys):
    out = tmp_path / "c"
    base = ["--n", "1", "--out", str(out), "--quiet", "--no-plots"]
    assert cli_run(_parse([*base, "--scheduler", address])) == 2
    _one_error(capsys, "--scheduler: ", address)
    assert not out.exists()
    # the same folder then takes a campaign on the local cores (not "already holds one")
    assert cli_run(_parse([*base, "--workers", "0", "--stop-after", "0"])) == 0
    assert (out / "manifest.json").is_file()


def test_a_damaged_scheduler_file_is_one_line(tmp_path, capsys):
    sched = tmp_path / "sched.json"
    sched.write_text("{not json", encoding="utf-8")
    out = tmp_path / "c"
    assert cli_run(_parse(["--n", "1", "--out", str(out), "--scheduler", str(sched)])) == 2
    _one_error(capsys, "--scheduler: ", "scheduler file")
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# --export and --explain

def _start(out: Path, *extra: str) -> None:
    """A campaign claimed in ``out`` (manifest written, nothing flown)."""
    assert cli_run(_parse(["--out", str(out), "--n", "3", "--seed", "7", "--workers", "0",
                           "--quiet", "--no-plots", "--stop-after", "0", *extra])) == 0


@pytest.mark.parametrize(("option", "named"), [(["--seed", "8"], "seed: 7 in DIR, 8 asked"),
                                               (["--radius-m", "90"], "config.radius_m"),
                                               (["--n", "5"], "n: 3 in DIR, 5 asked")])
@pytest.mark.parametrize("command", ["--export", "--explain"])
def test_export_and_explain_refuse_options_that_describe_another_campaign(
        command, option, named, tmp_path, capsys):
    out = tmp_path / "c"
    _start(out)
    capsys.readouterr()
    assert cli_run(_parse(["--out", str(out), command, "1", *option])) == 2
    _one_error(capsys, f"{command}: the campaign in ", named)
    assert not (out / "encounters").exists()


def test_export_refuses_an_index_beyond_the_campaign_as_explain_does(tmp_path, capsys):
    out = tmp_path / "c"
    _start(out)
    capsys.readouterr()
    assert cli_run(_parse(["--out", str(out), "--export", "1", "3"])) == 2
    _one_error(capsys, "--export: expected an index in 0..2, got 3")
    assert not (out / "encounters").exists()
    assert cli_run(_parse(["--out", str(out), "--explain", "3"])) == 2
    _one_error(capsys, "--explain: expected an index in 0..2, got 3")
    # without a campaign in DIR the range is the one asked for
    assert cli_run(_parse(["--out", str(tmp_path / "d"), "--n", "2", "--export", "2"])) == 2
    _one_error(capsys, "--export: expected an index in 0..1, got 2")


@pytest.mark.parametrize(("extra", "named"), [
    (["--explain", "2"], "--export, --explain: expected one of them"),
    (["--resume"], "--export: not used with --resume"),
    (["--stop-after", "3"], "--export: not used with --stop-after"),
    (["--workers", "2"], "--export: not used with --workers")])
def test_export_refuses_options_it_would_ignore(extra, named, tmp_path, capsys):
    out = tmp_path / "c"
    assert cli_run(_parse(["--out", str(out), "--export", "1", *extra])) == 2
    _one_error(capsys, named)
    assert not out.exists()


def test_explain_refuses_options_it_would_ignore(tmp_path, capsys):
    assert cli_run(_parse(["--out", str(tmp_path / "c"), "--explain", "1", "--resume"])) == 2
    _one_error(capsys, "--explain: not used with --resume")


# --------------------------------------------------------------------------------------------
# --resume

def test_resume_takes_an_option_at_its_default_as_no_change(tmp_path, capsys):
    out = tmp_path / "c"
    _start(out)
    capsys.readouterr()
    resume = ["--out", str(out), "--resume", "--workers", "0", "--quiet", "--stop-after", "0"]
    assert cli_run(_parse([*resume, "--prediction", "full", "--max-iterations", "60"])) == 0
    assert cli_run(_parse([*resume, "--max-iterations", "5"])) == 2
    _one_error(capsys, "planner_overrides: {} in DIR, {'max_iterations': 5} asked")
    # a campaign started with the default named keeps its manifest's meaning
    other = tmp_path / "d"
    _start(other, "--prediction", "full")
    manifest = json.loads((other / "manifest.json").read_text())
    assert manifest["planner_overrides"] == {}
    manifest["planner_overrides"] = {"prediction": "full"}      # as written before
    (other / "manifest.json").write_text(json.dumps(manifest))
    assert cli_run(_parse(["--out", str(other), "--resume", "--workers", "0", "--quiet",
                           "--stop-after", "0"])) == 0


# --------------------------------------------------------------------------------------------
# damaged folders, unusable --out

@pytest.mark.parametrize(("content", "named"), [('{"kind": "splinecas-campaign", "n": 3, '
                                                 '"seed": 1, "generator_version": 1}',
                                                 "no 'config'"),
                                                ("[1, 2]", "expected a JSON object"),
                                                ("{bad", "not JSON")])
@pytest.mark.parametrize("command", [["--resume"], ["--export", "1"], ["--explain", "1"],
                                     ["--n", "1"]])
def test_a_damaged_manifest_is_one_line(content, named, command, tmp_path, capsys):
    out = tmp_path / "c"
    out.mkdir()
    (out / "manifest.json").write_text(content, encoding="utf-8")
    resume = ["--resume"] if command == ["--n", "1"] else []
    code = cli_run(_parse(["--out", str(out), "--workers", "0", "--quiet", *command,
                           *resume]))
    assert code == 2
    _one_error(capsys, "manifest.json is damaged", named, "start the campaign again")


def _compare(argv: list[str]) -> int:
    from splinecas.compare.cli import main

    return main(argv)


def _must_not_fly(*args: object, **kwargs: object) -> None:
    raise AssertionError("flew before refusing")


@pytest.mark.parametrize("command", ["campaign", "compare"])
def test_an_unusable_out_is_one_line_before_anything_flies(command, tmp_path, capsys,
                                                           monkeypatch):
    import splinecas.compare.run

    monkeypatch.setattr(splinecas.compare.run, "run_compare", _must_not_fly)
    monkeypatch.setattr(runner, "_run_locked", _must_not_fly)
    blocker = tmp_path / "file"
    blocker.write_text("in the way")

    def run(out: str) -> int:
        if command == "campaign":
            return cli_run(_parse(["--out", out, "--n", "1", "--workers", "0", "--quiet"]))
        return _compare(["--out", out, "--n", "1", "--workers", "0", "--methods", "none",
                         "--quiet"])

    assert run("x" * 300) == 2
    _one_error(capsys, "--out: expected folder names of at most 255 bytes")
    assert run(str(tmp_path / ("y" * 256) / "sub")) == 2
    _one_error(capsys, "--out: expected folder names")
    for empty in ("", " "):
        assert run(empty) == 2
        _one_error(capsys, "--out: expected the name of a folder")
    assert run(str(blocker)) == 2
    _one_error(capsys, "exists and is not a folder")
    if command == "compare":        # (campaign: the folder is made in run_campaign)
        assert run(str(blocker / "sub")) == 2
        _one_error(capsys, "--out: cannot write to the folder")
    assert blocker.read_text() == "in the way"


def test_compare_refuses_an_unwritable_out_before_flying(tmp_path, capsys, monkeypatch):
    import splinecas.compare.run

    monkeypatch.setattr(splinecas.compare.run, "run_compare", _must_not_fly)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.access(locked, os.W_OK):  # (root writes into any folder, but not into procfs)
        if not os.path.isdir("/proc/self/fdinfo"):
            pytest.skip("no folder this user cannot write into")
        locked = Path("/proc/self/fdinfo")
    try:
        assert _compare(["--out", str(locked), "--n", "1", "--methods", "none"]) == 2
        _one_error(capsys, "--out: cannot write to the folder")
    finally:
        if locked.is_relative_to(tmp_path):
            locked.chmod(0o700)


# --------------------------------------------------------------------------------------------
# settings every encounter would fail with; runs that measured nothing

@pytest.mark.parametrize(("section", "named"), [
    ("{position_sigma_m: -5}", "surveillance.position_sigma_m: expected a number >= 0"),
    ("{update_s: 1, bogus: 2}", "surveillance.bogus: unknown key")])
def test_a_config_surveillance_section_is_checked_before_flying(section, named, tmp_path,
                                                                capsys):
    config = tmp_path / "c.yaml"
    config.write_text(f"surveillance: {section}\n", encoding="utf-8")
    out = tmp_path / "c"
    assert cli_run(_parse(["--out", str(out), "--n", "2", "--config", str(config),
                           "--workers", "0", "--quiet"])) == 2
    _one_error(capsys, "config: ", named)
    assert not out.exists()


def test_compare_refuses_a_decision_period_off_the_step_before_flying(tmp_path, capsys,
                                                                      monkeypatch):
    import splinecas.compare.run

    monkeypatch.setattr(splinecas.compare.run, "run_compare", _must_not_fly)
    assert _compare(["--out", str(tmp_path / "o"), "--n", "2", "--methods", "none,geometric",
                     "--decision-s", "0.3"]) == 2
    _one_error(capsys, "--decision-s: expected a positive multiple of the step 0.2 s, got 0.3")


def _bad_set(folder: Path) -> Path:
    folder.mkdir()
    for name in ("a.yaml", "b.yaml"):
        (folder / name).write_text("format: 1\nbogus_key: 1\n", encoding="utf-8")
    return folder


def test_a_campaign_of_error_rows_only_exits_nonzero(tmp_path, capsys):
    folder = _bad_set(tmp_path / "set")
    out = tmp_path / "c"
    assert cli_run(_parse(["--out", str(out), "--scenarios", str(folder), "--workers", "0",
                           "--quiet", "--no-plots"])) == 1
    captured = capsys.readouterr()
    assert "2 encounters (2 errors)" in captured.out
    assert captured.err.count("\n") == 1 and "every encounter is an error row" in captured.err
    assert (out / "summary.json").is_file()


def test_a_compare_method_without_one_run_exits_nonzero(tmp_path, capsys):
    folder = _bad_set(tmp_path / "set")
    out = tmp_path / "o"
    assert _compare(["--out", str(out), "--scenarios", str(folder), "--methods", "none",
                     "--workers", "0", "--quiet", "--no-plots"]) == 1
    assert "every run of none failed" in capsys.readouterr().err
    assert (out / "compare.json").is_file()


# --------------------------------------------------------------------------------------------
# --config keys that were dropped or only labels

def test_a_config_schedule_slip_is_carried_into_the_manifest_and_the_scenarios(tmp_path):
    from splinecas.scenario import load_scenario

    config = tmp_path / "c.yaml"
    config.write_text("planner: {schedule_slip_m: 50}\n", encoding="utf-8")
    out = tmp_path / "c"
    _start(out, "--config", str(config), "--horizon-s", "60")
    planner = json.loads((out / "manifest.json").read_text())["config"]["planner"]
    assert planner["schedule_slip_m"] == 50 and planner["horizon_s"] == 60
    assert cli_run(_parse(["--out", str(out), "--export", "0"])) == 0
    scenario = load_scenario(out / "encounters" / "enc-000000.yaml")
    assert scenario.planner.schedule_slip_m == 50 and scenario.planner.horizon_s == 60
    # the settings without it write the manifest as before (no key)
    _start(tmp_path / "d")
    planner = json.loads((tmp_path / "d" / "manifest.json").read_text())["config"]["planner"]
    assert "schedule_slip_m" not in planner


def test_a_config_condition_applies_its_preset(tmp_path, capsys):
    from splinecas.campaign.encounters import condition_config

    config = tmp_path / "c.yaml"
    config.write_text("condition: turn3\nradius_m: 120\n", encoding="utf-8")
    out = tmp_path / "c"
    _start(out, "--config", str(config))
    stored = json.loads((out / "manifest.json").read_text())["config"]
    preset = condition_config("turn3").to_dict()
    assert stored["condition"] == "turn3" and stored["radius_m"] == 120
    assert stored["turn_rate_deg_s"] == preset["turn_rate_deg_s"] != [0.0, 0.0]
    capsys.readouterr()
    other = ["--out", str(tmp_path / "d"), "--n", "1", "--config", str(config)]
    assert cli_run(_parse([*other, "--condition", "adsb"])) == 2
    _one_error(capsys, "config: condition: 'turn3' in the file, --condition 'adsb' asked")
    config.write_text("condition: turn33\n", encoding="utf-8")
    assert cli_run(_parse(other)) == 2
    _one_error(capsys, "config: condition: expected one of ", "got 'turn33'")
    assert not (tmp_path / "d").exists()


# --------------------------------------------------------------------------------------------
# a scenario set with a file that cannot be read

def test_an_unreadable_file_of_a_set_is_one_error_row(tmp_path, monkeypatch):
    import splinecas.scenario

    folder = _bad_set(tmp_path / "set")
    unreadable = str(folder / "b.yaml")

    def refuse(path: Path) -> str:
        if str(path) == unreadable:        # (as chmod 000 does, for a user who is not root)
            raise PermissionError(13, "Permission denied", unreadable)
        return digest(path)

    def load(path: object, *args: object, **kwargs: object) -> object:
        if str(path) == unreadable:
            raise PermissionError(13, "Permission denied", unreadable)
        return load_scenario(path, *args, **kwargs)

    digest, load_scenario = runner._file_digest, splinecas.scenario.load_scenario
    monkeypatch.setattr(runner, "_file_digest", refuse)
    monkeypatch.setattr(splinecas.scenario, "load_scenario", load)
    out = tmp_path / "c"
    result = runner.run_campaign(out, runner.ScenarioSetSpec(str(folder)), workers=0,
                                 plots=False)
    assert result.complete
    rows = {r["file"]: r for r in runner.read_rows(out)}
    assert "Permission denied" in rows["b.yaml"]["error"]
    assert "bogus_key" in rows["a.yaml"]["error"]
    files = json.loads((out / "manifest.json").read_text())["files"]
    assert [f["sha256"] for f in files if f["name"] == "b.yaml"] == ["unreadable"]


# --------------------------------------------------------------------------------------------
# a damaged part of the rows

@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_a_damaged_rows_part_is_named_with_what_to_do(damage, tmp_path, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from splinecas.campaign.evaluate import error_row

    out = tmp_path / "c"
    _start(out)
    good = out / "rows" / "part-a-00000.parquet"
    pq.write_table(pa.Table.from_pylist([error_row(0, "x")], schema=runner.arrow_schema()),
                   good)
    bad = out / "rows" / "part-b-00000.parquet"
    bad.write_bytes(b"" if damage == "empty" else good.read_bytes()[:40])
    capsys.readouterr()
    resume = ["--out", str(out), "--resume", "--workers", "0", "--quiet", "--stop-after", "0"]
    assert cli_run(_parse(resume)) == 2
    _one_error(capsys, f"rows: {bad} is damaged", "--resume")
    # as the message says: set aside, the campaign continues from the other parts
    bad.rename(bad.with_name(bad.name + ".damaged"))
    assert cli_run(_parse(resume)) == 0
    assert "stopped with 1/3 encounters" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# the directory lock

def test_the_lock_is_never_seen_without_its_pid_and_a_fresh_empty_one_is_held(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    with runner._directory_lock(out):
        assert (out / ".lock").read_text() == str(os.getpid())
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    assert not (out / ".lock").exists()
    # a lock being created by another process (not yet holding its pid) is held ...
    (out / ".lock").write_text("")
    with pytest.raises(runner.CampaignError, match="being written by another campaign"):
        with runner._directory_lock(out):
            pass
    assert (out / ".lock").exists()
    # ... and taken over once it is older than a process needs to write its pid
    old = time.time() - 2 * runner.LOCK_GRACE_S
    os.utime(out / ".lock", (old, old))
    with runner._directory_lock(out):
        assert (out / ".lock").read_text() == str(os.getpid())
    assert sorted(p.name for p in out.iterdir()) == []


def test_a_lock_of_a_process_that_ended_is_taken_over(tmp_path):
    import subprocess
    import sys

    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True).stdout.strip()
    out = tmp_path / "c"
    out.mkdir()
    (out / ".lock").write_text(ended)
    with runner._directory_lock(out):
        assert (out / ".lock").read_text() == str(os.getpid())
    (out / ".lock").write_text(str(os.getppid()))      # a live process: held
    with pytest.raises(runner.CampaignError, match=f"pid {os.getppid()}"):
        with runner._directory_lock(out):
            pass


# --------------------------------------------------------------------------------------------
# generator options with --scenarios: one rule for campaign and compare

@pytest.mark.parametrize("command", ["campaign", "compare"])
def test_generator_options_are_refused_with_scenarios(command, tmp_path, capsys, monkeypatch):
    import splinecas.compare.run

    monkeypatch.setattr(splinecas.compare.run, "run_compare", _must_not_fly)
    folder = _bad_set(tmp_path / "set")
    argv = ["--out", str(tmp_path / "o"), "--scenarios", str(folder), "--seed", "99",
            "--workers", "0", "--quiet"]
    if command == "campaign":
        code = cli_run(_parse([*argv, "--radius-m", "90"]))
        named = "--seed, --radius-m: not used with --scenarios"
    else:
        code = _compare([*argv, "--turbulence", "severe"])
        named = "--seed, --turbulence: not used with --scenarios"
    assert code == 2
    _one_error(capsys, named, "(the encounters are the files)")
    assert not (tmp_path / "o").exists()


def test_a_config_written_from_encounter_settings_names_no_condition(tmp_path):
    from splinecas.campaign.encounters import EncounterConfig

    config = tmp_path / "c.json"
    config.write_text(json.dumps(EncounterConfig(radius_m=120).to_dict()), encoding="utf-8")
    out = tmp_path / "c"
    _start(out, "--config", str(config))
    stored = json.loads((out / "manifest.json").read_text())["config"]
    assert stored == EncounterConfig(radius_m=120).to_dict()


@pytest.mark.parametrize(("text", "named"), [
    ("surveillance: bogus\n", "config: surveillance: expected one of exact"),
    ('radius_m: "150"\n', "config: radius_m: expected a number"),
    ("surveillance: {bogus: 1}\n", "config: surveillance.bogus: unknown key")])
def test_every_config_problem_says_it_is_in_the_config(text, named, tmp_path, capsys):
    config = tmp_path / "c.yaml"
    config.write_text(text)
    args = _parse(["--n", "2", "--out", str(tmp_path / "o"), "--config", str(config)])
    assert cli_run(args) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_manifest_with_a_count_written_as_text_is_damaged(tmp_path, capsys):
    out = tmp_path / "c"
    _start(out)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["seed"] = str(manifest["seed"])
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert cli_run(_parse(["--out", str(out), "--resume", "--workers", "0", "--quiet"])) == 2
    _one_error(capsys, "manifest.json is damaged", "seed: expected an integer")
