"""The child process of :class:`planner.local_server.LocalServer`: llama.cpp's HTTP server.

Run as a script (``python _llama_child.py CONFIG_JSON``), not as a module of the
package, so that the child imports nothing but ``xllamacpp`` (the package would pull in
JAX). Protocol with the parent:

* the child prints one JSON line on stdout, ``{"address": URL}`` once it listens or
  ``{"error": TEXT}`` when the server cannot start, then nothing more;
* it lives until its stdin reaches end of file (the parent closed it, or died), SIGTERM,
  or SIGINT; on Linux it also asks the kernel for SIGTERM when the parent dies, so no
  orphan can outlive an episode even after ``kill -9`` of the parent.
"""

import ctypes
import json
import os
import signal
import sys
import threading


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _say(**message) -> None:
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


def main() -> int:
    config = json.loads(sys.argv[1])
    parent = config["parent_pid"]
    _die_with_parent()
    if os.getppid() != parent:  # the parent died before prctl took effect
        return 1
    # The kernel's default action, not a Python handler: a handler runs only when the main
    # thread is back in bytecode, which it may never be while llama.cpp's code blocks; and
    # SIG_DFL also undoes an "ignore" inherited from whoever started the parent.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    cpus = config.get("cpus")
    if cpus and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, cpus)
        except OSError:  # a core outside this container's cpuset: run unpinned
            pass
    try:
        import xllamacpp

        p = xllamacpp.CommonParams()
        p.model.path = config["model_path"]
        p.model_alias = {config["alias"]}
        p.hostnames = ["127.0.0.1"]
        p.port = int(config["port"])
        p.n_ctx = int(config["n_ctx"])
        p.n_parallel = 1
        p.cpuparams.n_threads = int(config["threads"])
        p.cpuparams_batch.n_threads = int(config["threads"])
        p.warmup = False
        p.use_jinja = bool(config["use_jinja"])
        if config.get("chat_template"):
            p.chat_template = config["chat_template"]
        p.cache_prompt = True
        server = xllamacpp.Server(p)
        address = server.listening_address
    except Exception as err:  # reported to the parent, which raises it with context
        _say(error=f"{type(err).__name__}: {err}")
        return 1
    _say(address=address)
    # Block on stdin in a thread: the main thread stays free for signals.
    done = threading.Event()

    def watch_stdin() -> None:
        try:
            while sys.stdin.buffer.read(1024):
                pass
        finally:
            done.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    # No `del server` first: the kernel closes the socket and frees the model at exit, and
    # a destructor in native code is one more thing that could hold the exit up.
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
