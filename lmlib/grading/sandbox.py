"""The grader's side of the sandbox: start workers, call student functions, enforce limits.

One :class:`Zygote` per grading process forks one worker per exercise (see
:mod:`lmlib.grading._worker`).  :class:`Session` owns a worker: it sends the graded
cells, then each call, and waits for the reply with the test's wall-clock deadline;
on a timeout, a crash or a garbled reply it kills the worker's whole session and
raises :class:`SandboxError`, and the next test gets a fresh worker.
"""

from __future__ import annotations

import atexit
import json
import multiprocessing.util
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from . import codec
from ._worker import HEADER, recv_message, send_message
from .spec import SandboxError, StudentError

WORKER = Path(__file__).with_name("_worker.py")
MAX_REPLY = 64 * 1024 * 1024
SIGNAL_NAMES = {signal.SIGKILL: "SIGKILL", signal.SIGXCPU: "SIGXCPU", signal.SIGSEGV: "SIGSEGV",
                signal.SIGABRT: "SIGABRT", signal.SIGTERM: "SIGTERM", signal.SIGBUS: "SIGBUS",
                signal.SIGXFSZ: "SIGXFSZ"}


@dataclass
class Limits:
    """Resource limits of one worker (per exercise)."""

    memory: int = 512 * 1024 * 1024      # bytes of address space beyond the preloaded libraries
    cpu: int = 120                       # CPU seconds over the worker's life
    output: int = 1024 * 1024            # bytes: largest file the worker may write (stdout too)
    setup_timeout: float = 20.0          # wall seconds to run the graded cells
    budget: float = 120.0                # wall seconds for all of one exercise's tests


def _worker_env() -> dict:
    return {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8",
            "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}


class Zygote:
    """A long-lived fork server with numpy, scipy, sympy and lmlib already imported."""

    def __init__(self):
        self.proc = None
        self.sock = None
        self.owner = os.getpid()

    def _start(self) -> None:
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        self.proc = subprocess.Popen(
            [sys.executable, "-I", str(WORKER), str(child.fileno())], pass_fds=[child.fileno()],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=_worker_env(),
            cwd="/", start_new_session=True)
        child.close()
        self.sock = parent
        self.sock.settimeout(120)
        ready, _ = recv_message(self.sock)
        if not ready or ready.get("ready") is not True:
            raise RuntimeError("the sandbox worker failed to start")
        self.sock.settimeout(30)

    def _request(self, message: dict, fds=()) -> dict:
        for attempt in (0, 1):
            if self.proc is None or self.proc.poll() is not None:
                self._start()
            try:
                send_message(self.sock, message, fds)
                reply, _ = recv_message(self.sock)
                if reply is not None:
                    return reply
            except (OSError, ValueError):
                pass
            # The zygote died (a student could kill it when the grader is not root): restart.
            self.close()
            if attempt:
                raise RuntimeError("the sandbox fork server is not responding")
        raise AssertionError("unreachable")

    def spawn(self, fds, **request) -> int:
        return self._request(dict(op="spawn", **request), fds)["pid"]

    def status(self, pid: int, wait: float = 0.0) -> dict:
        try:
            return self._request({"op": "status", "pid": pid, "wait": wait})
        except RuntimeError:
            return {"gone": True}

    def close(self) -> None:
        if os.getpid() != self.owner:
            return          # a forked copy (a pool process): the fork server is not ours
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except OSError:
                pass
            self.proc.wait()
            self.proc = None


_ZYGOTE: Zygote | None = None


def zygote() -> Zygote:
    global _ZYGOTE
    if _ZYGOTE is None:
        _ZYGOTE = Zygote()
        # Stop (and reap) the fork server when this process ends, in a multiprocessing
        # child too (where atexit handlers do not run).
        atexit.register(_ZYGOTE.close)
        multiprocessing.util.Finalize(_ZYGOTE, _ZYGOTE.close, exitpriority=10)
    return _ZYGOTE


def _kill_uid(uid: int) -> None:
    """SIGKILL every live process owned by ``uid`` (a grading process's private uid)."""
    for _ in range(20):
        found = False
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/status") as fh:
                    fields = dict(line.split(":", 1) for line in fh if ":" in line)
            except OSError:
                continue
            try:
                owner = int(fields.get("Uid", "-1").split()[0])
            except (ValueError, IndexError):
                continue
            if owner == uid and not fields.get("State", "").strip().startswith("Z"):
                found = True
                try:
                    os.kill(int(entry), signal.SIGKILL)
                except OSError:
                    pass
        if not found:
            return
        time.sleep(0.01)


class Session:
    """One worker running one notebook's graded cells."""

    def __init__(self, exercise, cells, *, limits: Limits, uid=None, gid=None):
        self.exercise, self.cells, self.limits = exercise, cells, limits
        self.uid, self.gid = uid, gid
        self.pid = None
        self._reaped = False
        self.seq = 0
        self.deadline = None
        self.timeout = None
        self.defined = {}
        self.setup_error = None
        self.crashed = False
        self._tmp = Path(tempfile.mkdtemp(prefix="lmgrade-"))
        # Traversable but not listable: the worker reaches its scratch folder by path,
        # and cannot open the capture file (root-owned, 0600) or anything else here.
        os.chmod(self._tmp, 0o711)
        self._out_path = self._tmp / "output.txt"
        self._out_read = 0
        self.scratch = None

    # --- lifecycle ------------------------------------------------------------------
    def start(self) -> None:
        """Fork a worker and run the graded cells; sets ``defined`` or ``setup_error``."""
        self.close_worker()
        self.scratch = self._tmp / f"scratch{self.seq}"
        self.scratch.mkdir()
        if self.uid is not None:
            os.chown(self.scratch, self.uid, self.gid)
        os.chmod(self.scratch, 0o700)
        out_fd = os.open(self._out_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        req_r, self.req_w = os.pipe()
        self.resp_r, resp_w = os.pipe()
        try:
            self.pid = zygote().spawn(
                [req_r, resp_w, out_fd], scratch=str(self.scratch), uid=self.uid, gid=self.gid,
                limits={"memory": self.limits.memory, "cpu": self.limits.cpu,
                        "fsize": self.limits.output})
        finally:
            for fd in (req_r, resp_w, out_fd):
                os.close(fd)
        self.crashed = False
        self._reaped = False
        self.setup_error = None
        self.deadline = time.monotonic() + self.limits.setup_timeout
        self.timeout = self.limits.setup_timeout
        try:
            try:
                self._send({"cells": [list(c) for c in self.cells],
                            "forbidden": list(self.exercise.forbidden),
                            "exercise": self.exercise.id,
                            "functions": list(self.exercise.functions)})
            except OSError:
                self._died()
            reply = self._receive(0)
        except SandboxError as exc:
            self.setup_error = {"kind": "WorkerCrash", "message": exc.reason, "traceback": ""}
            return
        if reply["status"] == "ok":
            self.defined = reply["defined"]
        else:
            err = reply.get("error") or {}
            self.setup_error = {k: self._clean(err.get(k, "")) for k in
                                ("kind", "message", "traceback")}

    def close_worker(self) -> None:
        if self.pid is None:
            return
        if not self._reaped:
            # Once reaped, the pid may belong to someone else: never signal it then.
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except OSError:
                pass
            zygote().status(self.pid, wait=2.0)
        if self.uid is not None:
            _kill_uid(self.uid)
        for fd in (self.req_w, self.resp_r):
            try:
                os.close(fd)
            except OSError:
                pass
        self.pid = None

    def close(self) -> None:
        self.close_worker()
        shutil.rmtree(self._tmp, ignore_errors=True)

    # --- calls ------------------------------------------------------------------------
    def begin_test(self, timeout: float) -> None:
        if self.pid is None or self.crashed:
            self.seq += 1
            self.start()
        self.deadline = time.monotonic() + timeout
        self.timeout = timeout

    def call(self, name, args, kwargs, attrs=None, subs=None):
        if self.setup_error is not None:
            raise StudentError(self.setup_error["kind"], self.setup_error["message"],
                               self.setup_error.get("traceback", ""))
        self.seq += 1
        message = {"seq": self.seq, "name": name, "args": list(args), "kwargs": dict(kwargs),
                   "attrs": None if attrs is None else [str(a) for a in attrs],
                   "subs": None if subs is None else {str(k): float(v) for k, v in subs.items()}}
        try:
            self._send(message)
        except OSError:
            self._died()
        reply = self._receive(self.seq)
        if reply["status"] == "ok":
            try:
                return codec.from_plain(reply["value"])
            except codec.CodecError as exc:
                self._fail(f"the worker's reply was corrupted: {exc}")
        err = reply.get("error") or {}
        raise StudentError(str(err.get("kind", "Error")), self._clean(err.get("message", "")),
                           self._clean(err.get("traceback", "")))

    def _clean(self, text) -> str:
        """``text`` without this run's temporary paths, so feedback is the same every run."""
        return str(text).replace(str(self._tmp), "<scratch>")

    def _send(self, message) -> None:
        payload = codec.dumps(message)
        data = len(payload).to_bytes(HEADER, "big") + payload
        view = memoryview(data)
        while view:
            _, writable, _ = select.select([], [self.req_w], [], self._remaining())
            if not writable:
                self._timeout()
            view = view[os.write(self.req_w, view[: 1 << 16]):]

    def _remaining(self) -> float:
        return max(0.0, self.deadline - time.monotonic())

    def _read(self, n: int) -> bytes:
        chunks, got = [], 0
        while got < n:
            readable, _, _ = select.select([self.resp_r], [], [], self._remaining())
            if not readable:
                self._timeout()
            chunk = os.read(self.resp_r, min(n - got, 1 << 20))
            if not chunk:
                self._died()
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def _receive(self, seq: int) -> dict:
        size = int.from_bytes(self._read(HEADER), "big")
        if size > MAX_REPLY:
            self._fail(f"the reply is larger than {MAX_REPLY // (1024 * 1024)} MB "
                       "(or the worker's pipe was written to by the student's code)")
        raw = self._read(size)
        try:
            reply = json.loads(raw)
            ok = isinstance(reply, dict) and reply.get("seq") == seq and \
                reply.get("status") in ("ok", "error")
        except (ValueError, UnicodeDecodeError):
            ok = False
        if not ok:
            self._fail("the worker's reply was corrupted (did the code write to the "
                       "grader's pipe?)")
        return reply

    def _fail(self, reason: str):
        self.crashed = True
        self.close_worker()
        raise SandboxError(reason)

    def _timeout(self):
        self._fail(f"timed out: no answer within {self.timeout:g} s of wall-clock time "
                   "(an infinite loop, or far too slow)")

    def _died(self):
        pid = self.pid
        status = zygote().status(pid, wait=1.0)
        self._reaped = "running" not in status
        if "exit" in status:
            reason = (f"the worker process exited with status {status['exit']} while running "
                      "your code (sys.exit in a thread, os._exit, or similar)")
        elif "signal" in status:
            sig = status["signal"]
            name = SIGNAL_NAMES.get(sig, f"signal {sig}")
            reason = f"the worker process was killed by {name} while running your code"
            if sig == signal.SIGXCPU:
                reason += f" (CPU time limit of {self.limits.cpu} s exceeded)"
            elif sig == signal.SIGKILL:
                reason += " (it killed itself, or ran out of memory or time)"
        else:
            reason = "the worker process stopped answering (its reply pipe was closed)"
        self._fail(reason)

    # --- output ----------------------------------------------------------------------
    def take_output(self) -> str:
        """What the student's code printed since the last call (as text)."""
        try:
            with open(self._out_path, "rb") as fh:
                fh.seek(self._out_read)
                data = fh.read(self.limits.output + 1)
                self._out_read = fh.tell()
        except OSError:
            return ""
        return self._clean(data.decode("utf-8", errors="replace"))


class SandboxStudent:
    """The ``student`` a test receives: calls run in the sandboxed worker."""

    def __init__(self, session: Session):
        self._session = session

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self.call(name, *args, **kwargs)

    def call(self, name, *args, attrs=None, **kwargs):
        return self._session.call(name, args, kwargs, attrs=attrs)

    def evaluate_symbolic(self, name, subs: dict, *args, **kwargs):
        return self._session.call(name, args, kwargs, subs=subs)

    def has(self, name) -> bool:
        return bool(self._session.defined.get(name))

    @property
    def crashed(self) -> bool:
        return self._session.crashed
