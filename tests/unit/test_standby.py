"""The warm standby's entry point: released by ``go`` only, gone at end of input."""

from __future__ import annotations

import io
import subprocess

from services.common import procs, standby


def test_only_a_go_line_releases_the_standby():
    assert standby.wait_for_go(io.StringIO("go\n"))
    assert not standby.wait_for_go(io.StringIO(""))  # the supervisor's pipe closed
    assert not standby.wait_for_go(io.StringIO("stop\n"))
    assert procs.STANDBY_GO.decode().strip() == standby.GO


def test_bad_modules_get_a_one_line_error(capsys):
    assert standby.main([]) == standby.EXIT_USAGE
    assert standby.main(["services.no_such_service"]) == standby.EXIT_USAGE
    assert standby.main(["services.common"]) == standby.EXIT_USAGE  # no __main__
    err = capsys.readouterr().err
    assert "cannot import services.no_such_service" in err


def test_a_standby_whose_pipe_closes_exits_without_running_its_service():
    proc = procs.start_standby("services.tracker", ["--no-such-flag"], stderr=subprocess.PIPE)
    try:
        proc.stdin.close()  # type: ignore[union-attr]
        assert proc.wait(60) == 0  # never parsed the bad flag: it never ran
    finally:
        procs.stop_process(proc)


def test_a_released_standby_runs_the_service_main_with_its_argv():
    proc = procs.start_standby("services.tracker", ["--no-such-flag"], stderr=subprocess.PIPE)
    try:
        assert procs.release_standby(proc)
        err = proc.stderr.read()  # type: ignore[union-attr]
        assert proc.wait(60) == 2, err  # the tracker's own usage error
        assert b"--no-such-flag" in err
    finally:
        procs.stop_process(proc)
    assert not procs.release_standby(proc)  # exited: a cold start is needed
