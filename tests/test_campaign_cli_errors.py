"""``splinecas campaign`` and ``compare``: wrong arguments and damaged folders are one line
with exit 2 (or one error row), refused before anything is flown or written."""

from __future__ import annotations

import argparse
import http.server
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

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
