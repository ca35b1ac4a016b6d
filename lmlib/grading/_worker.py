"""The sandbox worker: a fork server ("zygote") and the student process it forks.

Started by the grader as ``python -I _worker.py CONTROL_FD``.  The zygote imports
numpy, scipy, sympy and lmlib once (about a second), then forks one child per
exercise to be graded, so each child starts in milliseconds.  The zygote never
imports the exercises or the tests: neither it nor its children hold an expected
value.

A child, before it runs any student code:

1. starts its own session (so the grader can kill it and everything it spawns);
2. sends stdout/stderr to a capture file opened by the grader, stdin from /dev/null;
3. moves to its scratch folder, and when started as root drops to an unprivileged
   uid/gid (it then cannot write the repository, the tests or the grader's output);
4. sets resource limits: CPU seconds, address space, file size, open files,
   processes, no core dumps;
5. removes lmlib's versions of the graded functions.

It then runs the graded cells and answers calls.  Requests and replies travel on
two dedicated pipes as length-prefixed JSON (:mod:`lmlib.grading.codec`); the
student's prints go to the capture file, so they cannot be mistaken for replies.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import sys

HEADER = 8
MAX_REQUEST = 256 * 1024 * 1024


def _root() -> str:
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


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


def _set_limits(limits: dict, dropped: bool) -> None:
    def lim(which, soft, hard=None):
        try:
            resource.setrlimit(which, (int(soft), int(hard if hard is not None else soft)))
        except (ValueError, OSError):
            pass

    lim(resource.RLIMIT_CORE, 0)
    lim(resource.RLIMIT_CPU, limits["cpu"], limits["cpu"] + 2)
    lim(resource.RLIMIT_FSIZE, limits["fsize"])
    lim(resource.RLIMIT_NOFILE, 256)
    # The address space already holds numpy, scipy and sympy: allow that much more.
    lim(resource.RLIMIT_AS, _vm_size() + limits["memory"])
    if dropped:
        # Counted per uid, and each grading slot has its own uid.
        lim(resource.RLIMIT_NPROC, 64)


def _child(req: dict, fds: list, sock: socket.socket) -> None:
    from lmlib.grading import _calls, codec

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

    scratch = req["scratch"]
    os.chdir(scratch)
    os.environ.update(HOME=scratch, TMPDIR=scratch, MPLCONFIGDIR=scratch, MPLBACKEND="Agg")
    dropped = False
    if req.get("uid") is not None and os.getuid() == 0:
        os.setgroups([])
        os.setgid(req["gid"])
        os.setuid(req["uid"])
        dropped = True
    _set_limits(req["limits"], dropped)

    try:
        setup = codec.loads(read_frame(req_r))
    except (EOFError, OSError, codec.CodecError):
        return
    cells = [(name, src) for name, src in setup["cells"]]
    names = {name for name, _ in cells}
    _calls.set_student_file_predicate(lambda filename: filename in names)
    _calls.remove_forbidden(setup["forbidden"], setup["exercise"])
    namespace = _calls.new_namespace()
    sys.argv = ["student"]

    def reply(message: dict) -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except BaseException:  # noqa: BLE001 - e.g. the file-size limit was hit
                pass
        write_frame(resp_w, json.dumps(message, allow_nan=False).encode())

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
        status, value = _calls.perform(namespace, message["name"], message["args"],
                                       message["kwargs"], message.get("attrs"),
                                       message.get("subs"))
        key = "value" if status == "ok" else "error"
        reply({"seq": message["seq"], "status": status, key: value})


def _status(pid: int, wait: float) -> dict:
    import time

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


def zygote(control_fd: int) -> None:
    sys.path.insert(0, _root())
    import numpy  # noqa: F401 - preloaded so that every child starts with them
    import sympy  # noqa: F401

    import lmlib  # noqa: F401
    from lmlib.grading import _calls, codec  # noqa: F401

    sock = socket.socket(fileno=control_fd)
    send_message(sock, {"ready": True})
    while True:
        try:
            req, fds = recv_message(sock, 3)
        except (OSError, ValueError):
            break
        if req is None:
            break
        if req["op"] == "spawn":
            pid = os.fork()
            if pid == 0:
                try:
                    _child(req, fds, sock)
                finally:
                    os._exit(0)
            for fd in fds:
                os.close(fd)
            send_message(sock, {"pid": pid})
        elif req["op"] == "status":
            send_message(sock, _status(req["pid"], req.get("wait", 0.0)))


if __name__ == "__main__":
    zygote(int(sys.argv[1]))
