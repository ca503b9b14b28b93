"""The review server at the HTTP level: same-origin writes only, no file paths, loopback only."""

from __future__ import annotations

import http.client
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_review_page_support import (
    FLAGGED_JUMP_INDEX,
    REVIEWER,
    build_review_warehouse,
    copy_review_warehouse,
    decision_of,
    decisions_by_state,
    query,
    running_server,
    warehouse_held_by_another_process,
)

from hopstudy.errors import HopstudyError
from hopstudy.review.server import TOKEN_HEADER, make_server


@pytest.fixture(scope="module")
def review_wh(tmp_path_factory):
    return build_review_warehouse(tmp_path_factory.mktemp("review_http"))


@pytest.fixture
def server(review_wh):
    with running_server(review_wh.path) as srv:
        yield srv


def request(srv, method: str, path: str, body: bytes | None = None, headers: dict | None = None,
            host: str | None = None):
    """One raw request (the path is sent byte for byte, as an attacker would send it)."""
    con = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    try:
        con.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        con.putheader("Host", host or f"127.0.0.1:{srv.port}")
        for k, v in (headers or {}).items():
            con.putheader(k, v)
        if body is not None:
            con.putheader("Content-Length", str(len(body)))
        con.endheaders(body)
        resp = con.getresponse()
        return resp.status, dict(resp.getheaders()), resp.read()
    finally:
        con.close()


def good_headers(srv, **override) -> dict:
    headers = {
        "Origin": f"http://127.0.0.1:{srv.port}",
        "Content-Type": "application/json",
        TOKEN_HEADER: srv.token,
    }
    headers.update(override)
    return {k: v for k, v in headers.items() if v is not None}


def decision_body(jump_id: str, decision: str = "accepted", reason: str | None = None) -> bytes:
    return json.dumps({"jump_id": jump_id, "decision": decision, "reason": reason}).encode()


def test_page_embeds_this_servers_token_and_serves_only_its_assets(server, review_wh):
    status, headers, page = request(server, "GET", "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html")
    token = re.search(rb'name="hopstudy-token" content="([^"]+)"', page).group(1).decode()
    assert token == server.token and len(token) >= 32
    assert "script-src 'self'" in headers["Content-Security-Policy"]
    for asset, ctype in (("/static/review.js", "text/javascript"), ("/static/review.css", "text/css")):
        status, headers, body = request(server, "GET", asset)
        assert status == 200 and headers["Content-Type"].startswith(ctype) and len(body) > 1000
    for asset in ("/", "/static/review.js", "/static/review.css"):
        text = request(server, "GET", asset)[2].replace(b"http://www.w3.org/2000/svg", b"")
        assert not re.search(rb"https?://|//[a-z0-9.-]+\.[a-z]{2,}/", text), f"{asset} refers to another site"
    other = make_server(review_wh.path, port=0)
    try:
        assert other.token != server.token
    finally:
        other.server_close()


def test_queue_and_jump_api_answer_from_the_warehouse(server, review_wh):
    status, _, body = request(server, "GET", "/api/queue")
    queue = json.loads(body)
    assert status == 200 and queue["reviewer"] == REVIEWER
    assert queue["progress"]["total"] == len(review_wh.jump_ids) == 25
    flagged = {row["jump_id"]: row["auto_flags"] for row in queue["jumps"]}
    assert "dropped_packets" in flagged[review_wh.flagged_jump_id]
    status, _, body = request(server, "GET", "/api/jump/" + review_wh.flagged_jump_id.replace("/", "%2F"))
    trace = json.loads(body)
    assert status == 200 and len(trace["samples"]["t_s"]) == len(trace["samples"]["com_m"]) > 100
    assert trace["auto_flags"] == ["dropped_packets"] and trace["decision"] == "pending"
    events = {e["name"]: e["t_s"] for e in trace["events"]}
    truth = review_wh.truth.jumps[FLAGGED_JUMP_INDEX - 1]
    assert abs(events["release"] - truth.t_release_s) < 0.005
    assert abs(events["apex"] - truth.t_apex_s) < 0.005
    assert abs(trace["apex"]["apex_m"] - truth.apex_com_m) < 0.001
    status, _, body = request(server, "GET", "/api/jump/" + review_wh.flagged_jump_id)
    assert status == 200 and json.loads(body)["events"] == trace["events"]
    status, _, body = request(server, "GET", "/api/jump/NO-SUCH%2F99")
    assert status == 404 and "no such jump" in json.loads(body)["error"]


@pytest.mark.parametrize(
    "case",
    ["foreign_origin", "null_origin", "no_origin_no_referer", "foreign_referer", "https_origin",
     "form_content_type", "text_plain", "no_token", "wrong_token", "origin_other_port"],
)
def test_cross_origin_or_unauthenticated_write_is_refused_and_changes_nothing(server, review_wh, case):
    jump_id = review_wh.jump_ids[0]
    before = decision_of(review_wh.path, jump_id)
    n_decisions = query(review_wh.path, "SELECT count(*) FROM review_decisions")
    port = server.port
    headers = {
        "foreign_origin": good_headers(server, Origin="http://evil.example"),
        "null_origin": good_headers(server, Origin="null"),
        "no_origin_no_referer": good_headers(server, Origin=None),
        "foreign_referer": good_headers(server, Origin=None, Referer="http://evil.example/page"),
        "https_origin": good_headers(server, Origin=f"https://127.0.0.1:{port}"),
        "form_content_type": good_headers(server, **{"Content-Type": "application/x-www-form-urlencoded"}),
        "text_plain": good_headers(server, **{"Content-Type": "text/plain"}),
        "no_token": good_headers(server, **{TOKEN_HEADER: None}),
        "wrong_token": good_headers(server, **{TOKEN_HEADER: "x" * 43}),
        "origin_other_port": good_headers(server, Origin=f"http://127.0.0.1:{port + 1}"),
    }[case]
    status, _, body = request(server, "POST", "/api/decision", decision_body(jump_id), headers)
    assert status == 403, body
    assert query(review_wh.path, "SELECT count(*) FROM review_decisions") == n_decisions
    assert decision_of(review_wh.path, jump_id) == before
    assert before[0] == "pending"


def test_rebound_host_name_is_refused(server):
    for path in ("/", "/api/queue"):
        status, _, body = request(server, "GET", path, host=f"evil.example:{server.port}")
        assert status == 403 and b"hopstudy-token" not in body


def test_same_origin_write_with_token_lands_in_the_warehouse(server, review_wh):
    jump_id = review_wh.jump_ids[-1]
    assert decision_of(review_wh.path, jump_id)[0] == "pending"
    headers = good_headers(server, Origin=None, Referer=f"http://localhost:{server.port}/#x")
    status, _, body = request(server, "POST", "/api/decision", decision_body(jump_id), headers)
    assert status == 200, body
    decision, by, at = decision_of(review_wh.path, jump_id)
    assert (decision, by) == ("accepted", REVIEWER) and at is not None
    assert query(review_wh.path, "SELECT method FROM review_decisions WHERE jump_id = ?", [jump_id]) == [("page",)]
    assert json.loads(body)["progress"]["accepted"] == decisions_by_state(review_wh.path)["accepted"]
    status, _, body = request(server, "POST", "/api/decision",
                              decision_body(review_wh.jump_ids[-2], "rejected", "  "), good_headers(server))
    assert status == 400 and "reason" in json.loads(body)["error"]
    assert decision_of(review_wh.path, review_wh.jump_ids[-2])[0] == "pending"


@pytest.mark.parametrize(
    "path",
    ["/static/../../etc/passwd", "/static/%2e%2e/%2e%2e/etc/passwd", "/static/..%2f..%2fetc%2fpasswd",
     "/static/%2e%2e%2fserver.py", "/static/../server.py", "/static/review.html", "/static/review.js/../x",
     "/static/REVIEW.JS", "/static/", "/static/review.js%00", "/../../../../etc/passwd", "/etc/passwd",
     "//etc/passwd", "/static//etc/passwd"],
)
def test_no_file_path_is_served_from_the_request(server, path):
    status, _, body = request(server, "GET", path)
    assert status == 404
    assert b"root:" not in body and b"import" not in body


def test_server_listens_on_loopback_only(review_wh):
    with pytest.raises(HopstudyError, match="not 127.0.0.1|not a loopback"):
        make_server(review_wh.path, port=0, host="0.0.0.0")
    with pytest.raises(HopstudyError):
        make_server(review_wh.path, port=0, host="::")
    srv = make_server(review_wh.path, port=0, host="localhost")
    try:
        assert srv.server_address[0] == "127.0.0.1"
        assert srv.socket.getsockname()[0] == "127.0.0.1"
        outward = _outward_address()
        if outward is not None:
            with pytest.raises(OSError):
                socket.create_connection((outward, srv.port), timeout=2).close()
    finally:
        srv.server_close()


def _outward_address() -> str | None:
    """This machine's non-loopback IPv4 address, if it has one (no packet is sent)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("192.0.2.1", 9))
        address = probe.getsockname()[0]
    except OSError:
        return None
    finally:
        probe.close()
    return None if address.startswith("127.") or address == "0.0.0.0" else address


def test_busy_warehouse_answers_503_json(server, review_wh):
    with warehouse_held_by_another_process(review_wh.path):
        started = time.monotonic()
        status, _, body = request(server, "GET", "/api/queue")
        assert status == 503 and json.loads(body)["busy"] is True
        assert "busy" in json.loads(body)["error"]
        assert time.monotonic() - started < 5
    assert request(server, "GET", "/api/queue")[0] == 200


# Python started as from a shell: Ctrl-C (SIGINT) neither ignored nor blocked, whatever signal state the
# test process is in (the interpreter, then exec'd with the given arguments)
_RESET_SIGINT = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL);"
                 " signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT});"
                 " os.execv(sys.executable, [sys.executable, *sys.argv[1:]])")
AS_FROM_A_TERMINAL = (sys.executable, "-c", _RESET_SIGINT)


def _signal_state(pid: int) -> str:
    """The process's pending, blocked, ignored and caught signal masks, for a failure message."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError as exc:
        return f"no signal state for {pid}: {exc}"
    return f"{pid}: " + " ".join(x.replace("\t", "") for x in lines if x.startswith(("SigPnd", "ShdPnd", "SigBlk",
                                                                                       "SigIgn", "SigCgt")))


def test_review_command_serves_the_page_on_loopback(review_wh):
    env = {**os.environ, "USER": "lab-ana", "LOGNAME": "lab-ana", "PYTHONUNBUFFERED": "1",
           "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen(
        [*AS_FROM_A_TERMINAL, "-m", "hopstudy", "review", "--no-browser", "--port", "0", "--by", "lab-bo",
         "--warehouse", str(review_wh.path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        line = proc.stdout.readline()
        url = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert url, (line, proc.stderr.read() if proc.poll() is not None else "")
        port = int(url.group(1))
        con = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        con.request("GET", "/api/queue")
        queue = json.loads(con.getresponse().read())
        con.close()
        assert queue["reviewer"] == "lab-bo" and queue["progress"]["total"] == len(review_wh.jump_ids)
    finally:
        proc.send_signal(signal.SIGINT)
        stopped_at, signals = time.monotonic(), "exited"
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            signals = _signal_state(proc.pid)
            proc.send_signal(signal.SIGABRT)  # the fault handler writes every thread's stack to stderr
            proc.wait()
            rc = None
        assert rc == 0, (f"exit status {rc} {time.monotonic() - stopped_at:.1f} s after Ctrl-C; {signals};"
                         f" this process: {_signal_state(os.getpid())}; stderr: {proc.stderr.read()}")


def test_whole_experiment_decision_needs_the_same_checks_and_writes_one_transaction(review_wh, tmp_path):
    own = copy_review_warehouse(review_wh, tmp_path)  # the module's warehouse may hold decisions by now
    exp = own.jump_ids[0].split("/")[0]
    before = decisions_by_state(own.path)
    last_id = query(own.path, "SELECT coalesce(max(decision_id), 0) FROM review_decisions")[0][0]
    body = json.dumps({"experiment_id": exp, "decision": "rejected", "reason": "rail not vertical"}).encode()
    with running_server(own.path) as srv:
        for headers in (good_headers(srv, **{TOKEN_HEADER: "wrong"}), good_headers(srv, Origin="http://evil.example")):
            status, _, _ = request(srv, "POST", "/api/experiment-decision", body, headers)
            assert status == 403
        assert decisions_by_state(own.path) == before
        status, _, answer = request(srv, "POST", "/api/experiment-decision",
                                    json.dumps({"experiment_id": exp, "decision": "rejected"}).encode(), good_headers(srv))
        assert status == 400 and "reason" in json.loads(answer)["error"]
        status, _, answer = request(srv, "POST", "/api/experiment-decision",
                                    json.dumps({"experiment_id": "D9-E9", "decision": "accepted"}).encode(),
                                    good_headers(srv))
        assert status == 404
        status, _, answer = request(srv, "POST", "/api/experiment-decision", body, good_headers(srv))
        assert status == 200, answer
        result = json.loads(answer)
        assert result["n_decided"] == len(own.jump_ids) and result["progress"]["rejected"] == len(own.jump_ids)
        assert {r["decision"] for r in result["jumps"]} == {"rejected"}
    assert decisions_by_state(own.path) == {"rejected": len(own.jump_ids)}
    assert query(own.path, "SELECT decision, reason, decided_by, method, count(DISTINCT decided_at), count(*)"
                           " FROM review_decisions WHERE decision_id > ? GROUP BY ALL", [last_id]) == [
        ("rejected", "rail not vertical", REVIEWER, "page", 1, len(own.jump_ids))]
