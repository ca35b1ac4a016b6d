"""The sandbox worker: a fork server ("zygote") and the student process it forks.

The grader copies this module, :mod:`._calls` and :mod:`.codec` into a runtime
folder as the package ``lmgrade_rt`` and starts ``python -I -S`` on it inside the
sandbox (:mod:`lmgrade.sandbox`), so nothing of the repository is imported.
The zygote imports numpy, scipy and sympy once (about 1.6 s of CPU), but never
lmlib: each child it forks puts the exercise's *student view* of lmlib
(:mod:`lmgrade.view`) first on ``sys.path`` and imports lmlib from there.
Neither the zygote nor its children ever hold a test or an expected value.

A child, before it runs any student code:

1. starts its own session, sends stdout/stderr to a capture file opened by the
   grader, stdin from /dev/null, and moves to the scratch folder;
2. in ``uid`` mode (the zygote is root, without namespaces) drops to the private
   unprivileged uid/gid;
3. sets resource limits: CPU seconds (per call, below a lifetime cap), address
   space, file size, open files, processes, no core dumps.

``reset`` (asked by the grader between workers and between exercises) kills every
process the children started and wipes the scratch folder: inside a PID namespace
that is every process but the namespace's init and the zygote; in ``uid`` mode every
process of the private uid, whatever its state (a zombie thread-group leader whose
other threads still run is killed too).  The zygote makes itself non-dumpable, so a
child (same uid inside the sandbox) cannot ptrace it or read its memory; a child
can only kill it, which ends the whole sandbox and is reported as that
submission's crash.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import signal
import socket
import sys
import time

HEADER = 8
MAX_REQUEST = 256 * 1024 * 1024


def write_frame(fd: int, payload: bytes) -> None:
    data = len(payload).to_bytes(HEADER, "big") + payload
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def read_exact(fd: int, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = os.read(fd, min(n - got, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def read_frame(fd: int) -> bytes:
    size = int.from_bytes(read_exact(fd, HEADER), "big")
    if size > MAX_REQUEST:
        raise EOFError
    return read_exact(fd, size)


def send_message(sock: socket.socket, message: dict, fds=()) -> None:
    """One length-prefixed JSON message on the control socket, with file descriptors."""
    data = json.dumps(message).encode()
    payload = len(data).to_bytes(4, "big") + data
    sent = socket.send_fds(sock, [payload], list(fds)) if fds else 0
    if sent < len(payload):
        sock.sendall(payload[sent:])


def recv_message(sock: socket.socket, max_fds: int = 0):
    """``(message, fds)`` from the control socket; ``(None, [])`` when it is closed.

    A stream socket (not SOCK_SEQPACKET, which macOS lacks), so messages carry their
    length; requests and replies alternate, so a read never holds two messages.
    """
    if max_fds:
        data, fds, _flags, _addr = socket.recv_fds(sock, 1 << 16, max_fds)
    else:
        data, fds = sock.recv(1 << 16), []
    while data and len(data) < 4:
        more = sock.recv(1 << 16)
        if not more:
            return None, fds
        data += more
    if not data:
        return None, fds
    size = int.from_bytes(data[:4], "big")
    while len(data) < 4 + size:
        more = sock.recv(1 << 16)
        if not more:
            return None, fds
        data += more
    return json.loads(data[4:4 + size]), fds


def _vm_size() -> int:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _lim(which, soft, hard=None) -> None:
    try:
        resource.setrlimit(which, (int(soft), int(hard if hard is not None else soft)))
    except (ValueError, OSError):
        pass


def _set_limits(limits: dict) -> None:
    _lim(resource.RLIMIT_CORE, 0)
    # The hard CPU limit is the worker's lifetime cap; each call lowers the soft one
    # to the test's own allowance (see _cpu_allowance).
    _lim(resource.RLIMIT_CPU, limits["cpu"], limits["cpu"] + 2)
    _lim(resource.RLIMIT_FSIZE, limits["fsize"])
    _lim(resource.RLIMIT_NOFILE, 256)
    # The address space already holds numpy, scipy and sympy: allow that much more.
    _lim(resource.RLIMIT_AS, _vm_size() + limits["memory"])
    if limits.get("nproc"):
        _lim(resource.RLIMIT_NPROC, limits["nproc"])


def _cpu_allowance(seconds) -> None:
    """Let the coming call use ``seconds`` more CPU seconds (SIGXCPU past that)."""
    if not seconds:
        return
    usage = resource.getrusage(resource.RUSAGE_SELF)
    used = usage.ru_utime + usage.ru_stime
    _soft, hard = resource.getrlimit(resource.RLIMIT_CPU)
    soft = int(math.ceil(used + float(seconds)))
    if hard != resource.RLIM_INFINITY:
        soft = min(soft, hard)
    try:
        resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))
    except (ValueError, OSError):
        pass


def _child(cfg: dict, req: dict, fds: list, sock: socket.socket) -> None:
    from . import _calls, codec

    os.setsid()
    sock.close()
    req_r, resp_w, out_fd = fds
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(out_fd, 1)
    os.dup2(out_fd, 2)
    os.close(devnull)
    os.close(out_fd)
    for sig in (signal.SIGCHLD, signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    # Writing past the file-size limit then fails with OSError (EFBIG) in the student's
    # print, instead of killing the process without a word.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    scratch = cfg["scratch"]
    os.chdir(scratch)
    os.environ.update(HOME=scratch, TMPDIR=scratch, MPLCONFIGDIR=scratch, MPLBACKEND="Agg",
                      NUMBA_CACHE_DIR=scratch)
    if req.get("uid") is not None and os.getuid() == 0:
        os.setgroups([])
        os.setgid(req["gid"])
        os.setuid(req["uid"])
    _set_limits(req["limits"])

    # The exercise's student view of lmlib, first on the path: this is the only lmlib
    # the student's code can import.
    import importlib

    sys.path.insert(0, cfg["view"])
    importlib.invalidate_caches()

    try:
        setup = codec.loads(read_frame(req_r))
    except (EOFError, OSError, codec.CodecError):
        return
    cells = [(name, src) for name, src in setup["cells"]]
    names = {name for name, _ in cells}
    _calls.set_student_file_predicate(lambda filename: filename in names)
    namespace = _calls.new_namespace()
    sys.argv = ["student"]

    def reply(message: dict) -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except BaseException:  # noqa: BLE001 - e.g. the file-size limit was hit
                pass
        write_frame(resp_w, json.dumps(message, allow_nan=False).encode())

    _cpu_allowance(setup.get("cpu"))
    error = _calls.exec_cells(namespace, cells)
    if error is not None:
        reply({"seq": 0, "status": "error", "error": error})
    else:
        reply({"seq": 0, "status": "ok",
               "defined": _calls.defined_functions(namespace, setup["functions"])})
    while True:
        try:
            message = codec.loads(read_frame(req_r))
        except (EOFError, OSError, codec.CodecError):
            break
        _cpu_allowance(message.get("cpu"))
        status, value = _calls.perform(namespace, message["name"], message["args"],
                                       message["kwargs"], message.get("attrs"),
                                       symbolic=bool(message.get("symbolic")))
        key = "value" if status == "ok" else "error"
        reply({"seq": message["seq"], "status": status, key: value})


def _status(pid: int, wait: float) -> dict:
    deadline = time.monotonic() + wait
    while True:
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return {"gone": True}
        if done:
            if os.WIFSIGNALED(status):
                return {"signal": os.WTERMSIG(status)}
            return {"exit": os.WEXITSTATUS(status)}
        if time.monotonic() >= deadline:
            return {"running": True}
        time.sleep(0.005)


def _busy(pid: int):
    """Seconds the busiest thread of ``pid`` has run or waited for a CPU (None: unknown).

    From ``/proc/<pid>/task/*/schedstat`` (time on a CPU, time queued for one, in ns):
    what is left of the wall-clock time is time the worker *chose* to wait (a sleep, a
    blocking read), which does not grow with the machine's load.  The grader's
    wall-clock backstop counts only that (:class:`lmgrade.sandbox.Session`).
    """
    best = None
    try:
        tasks = os.listdir(f"/proc/{int(pid)}/task")
    except (OSError, ValueError):
        return None
    for tid in tasks:
        try:
            with open(f"/proc/{int(pid)}/task/{tid}/schedstat") as fh:
                run, queued = fh.read().split()[:2]
            busy = (int(run) + int(queued)) / 1e9
        except (OSError, ValueError):
            continue
        best = busy if best is None else max(best, busy)
    return best


def _proc_status(pid: str) -> dict:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return dict(line.split(":", 1) for line in fh if ":" in line)
    except OSError:
        return {}


def _targets(cfg: dict) -> list:
    """Live processes the children left: what ``reset`` must kill."""
    me = os.getpid()
    out = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for entry in entries:
        if not entry.isdigit() or int(entry) in (1, me):
            continue
        fields = _proc_status(entry)
        if not fields:
            continue
        if cfg.get("pidns"):
            pass                              # every process here is the children's
        elif cfg.get("sweep_uid") is not None:
            try:
                if int(fields.get("Uid", "-1").split()[0]) != cfg["sweep_uid"]:
                    continue
            except (ValueError, IndexError):
                continue
        else:
            continue
        # A zombie whose thread group is empty is only waiting to be reaped; one whose
        # other threads still run (the main thread exited) is alive and is killed.
        zombie = fields.get("State", "").strip().startswith("Z")
        threads = int(fields.get("Threads", "1").strip() or "1")
        if zombie and threads <= 1:
            continue
        out.append(int(entry))
    return out


def _wipe(folder: str) -> None:
    def onerror(func, path, _exc):
        try:
            os.chmod(os.path.dirname(path), 0o700)
            os.chmod(path, 0o700)
            func(path)
        except OSError:
            pass

    try:
        entries = os.listdir(folder)
    except OSError:
        return
    for name in entries:
        path = os.path.join(folder, name)
        try:
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path, onerror=onerror)
            else:
                os.unlink(path)
        except OSError:
            onerror(os.unlink, path, None)


def _reap() -> None:
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def _reset(cfg: dict, children: set) -> dict:
    for pid in list(children):
        try:
            os.killpg(pid, signal.SIGKILL)
        except OSError:
            pass
    deadline = time.monotonic() + 5.0
    clean = False
    while time.monotonic() < deadline:
        _reap()
        left = _targets(cfg)
        if not left:
            clean = True
            break
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        time.sleep(0.005)
    _reap()
    children.clear()
    _wipe(cfg["scratch"])
    return {"reset": clean}


def _preload() -> None:
    import numpy  # noqa: F401 - preloaded so that every child starts with them
    import scipy.linalg  # noqa: F401
    import scipy.optimize  # noqa: F401
    import scipy.spatial  # noqa: F401
    import scipy.stats  # noqa: F401
    import sympy  # noqa: F401

    # Not numba: lmlib imports it lazily, and the views leave its kernels out.
    try:
        import site

        site.setquit()          # exit() and quit(), which -S leaves out
    except Exception:  # noqa: BLE001
        pass
    from . import _calls, codec  # noqa: F401


def _non_dumpable() -> None:
    """PR_SET_DUMPABLE = 0: a same-uid child cannot ptrace this process or read its memory."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(4, 0, 0, 0, 0)
    except Exception:  # noqa: BLE001 - not Linux
        pass


def main(control_fd: int, cfg: dict) -> None:
    if cfg.get("pidns") and os.getpid() > 3:
        cfg["pidns"] = False            # not the first process of a PID namespace: never sweep
    _preload()
    sock = socket.socket(fileno=control_fd)
    _non_dumpable()
    os.makedirs(cfg["scratch"], exist_ok=True)
    children: set = set()
    send_message(sock, {"ready": True, "pid": os.getpid()})
    while True:
        try:
            req, fds = recv_message(sock, 3)
        except (OSError, ValueError):
            break
        if req is None:
            break
        op = req.get("op")
        if op == "spawn":
            pid = os.fork()
            if pid == 0:
                try:
                    _child(cfg, req, fds, sock)
                finally:
                    os._exit(0)
            for fd in fds:
                os.close(fd)
            children.add(pid)
            send_message(sock, {"pid": pid})
        elif op == "status":
            status = _status(req["pid"], req.get("wait", 0.0))
            if "running" not in status:
                children.discard(req["pid"])
            send_message(sock, status)
        elif op == "stat":
            send_message(sock, {"busy": _busy(req.get("pid", -1))})
        elif op == "reset":
            send_message(sock, _reset(cfg, children))
        elif op == "probe":
            send_message(sock, _probe(req.get("modules", []), req.get("uid")))
        else:
            send_message(sock, {"error": f"unknown op {op!r}"})


def reap_child_report(pid: int, fd: int) -> bytes:
    """What a forked child wrote to the pipe ``fd`` (read to its end, then closed), once
    the child is reaped."""
    data = b""
    while True:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        data += chunk
    os.close(fd)
    os.waitpid(pid, 0)
    return data


def _probe(modules, uid=None) -> dict:
    """Import each module in a forked child (so nothing stays loaded), as the workers'
    uid; returns the ones that fail."""
    missing = {}
    for name in modules:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            try:
                if uid is not None and os.getuid() == 0:
                    os.setgroups([])
                    os.setgid(uid)
                    os.setuid(uid)
                __import__(name)
                msg = b""
            except BaseException as exc:  # noqa: BLE001
                msg = f"{type(exc).__name__}: {exc}".encode()[:500]
            os.write(w, msg)
            os._exit(0)
        os.close(w)
        data = reap_child_report(pid, r)
        if data:
            missing[name] = data.decode("utf-8", "replace")
    return {"missing": missing}


if __name__ == "__main__":
    main(int(sys.argv[1]), json.loads(sys.argv[2]))
