"""bench/report.py's runner: the network namespace each command runs in, running one command with its logs and
timeout, and running one stage into its rows (parsed figures, or its expected rows saying why there are none)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

from report_core import FAILED, ROOT, Result, Row, Stage, StageError, duration


def netns_prefix() -> list[str]:
    """``unshare -rn`` with loopback up, where this machine allows it, else nothing (the run shares its ports)."""
    if not shutil.which("unshare") or not shutil.which("ip"):
        return []
    prefix = ["unshare", "-rn", "sh", "-c", 'ip link set lo up && exec "$@"', "sh"]
    try:
        ok = subprocess.run([*prefix, "true"], capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        ok = False
    return prefix if ok else []


def run_command(argv: list[str], log: Path, timeout: float, env: dict, progress: Callable[[str], None]) -> Result:
    """Runs ``argv`` in the repository root, its stdout and stderr into ``log``.out / .err; kills its process
    group past ``timeout`` seconds (rc None)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    out_path, err_path = log.with_suffix(".out"), log.with_suffix(".err")
    start = time.monotonic()
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)
        rc: int | None = None
        next_note = 120.0
        while True:
            try:
                rc = proc.wait(timeout=5.0)
                break
            except subprocess.TimeoutExpired:
                spent = time.monotonic() - start
                if spent > timeout:
                    os.killpg(proc.pid, 15)
                    try:
                        proc.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        os.killpg(proc.pid, 9)
                        proc.wait()
                    rc = None
                    break
                if spent > next_note:
                    progress(f"    ... still running ({duration(spent)})")
                    next_note += 120.0
    return Result(rc, time.monotonic() - start, out_path.read_text(errors="replace"),
                  err_path.read_text(errors="replace"), log)


def _why(res: Result, timeout: float) -> str:
    if res.rc is None:
        return f"ran past its {duration(timeout)} timeout"
    tail = [line.strip() for line in re.split(r"[\r\n]+", res.stderr) if line.strip()]
    last = tail[-1][:200] if tail else "no output on stderr"
    return f"exit code {res.rc}: {last}"


def run_stage(stage: Stage, ctx: dict, env: dict, netns: list[str], progress: Callable[[str], None]) -> None:
    """Runs one stage and fills its rows: parsed figures, or its expected rows saying why there are none."""
    def placeholder(figure: str, met: str) -> None:
        stage.rows = [Row(what, figure, goal, met, stage.shown) for what, goal in stage.expected]

    if stage.skip:
        placeholder(stage.skip, "not measured")
        return
    try:
        argv = stage.argv(ctx)
        res = run_command([*(netns if stage.netns else []), *argv], ctx["work"] / "logs" / stage.key,
                          stage.timeout, env, progress)
        stage.result = res
        if res.rc != 0 and not stage.key.startswith("suite-"):
            raise StageError(_why(res, stage.timeout))
        if res.rc is None:
            raise StageError(_why(res, stage.timeout))
        stage.rows = stage.parse(res, ctx)
    except Exception as e:  # noqa: BLE001 (a stage's failure is its rows' figure; the report goes on)
        what = str(e) if isinstance(e, StageError) else f"{type(e).__name__}: {e}"
        stage.error = f"{what}; log: {ctx['work'] / 'logs' / stage.key}.err"
        placeholder(f"{FAILED}: {stage.error}", FAILED)
