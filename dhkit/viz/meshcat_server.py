"""The Meshcat process: Meshcat's bridge in a child process bound to one interface, and the visualizer on it.

Meshcat's own server listens on all interfaces; :class:`MeshcatServer` starts it bound to 127.0.0.1
unless told otherwise, and makes sure the process dies with us (SIGTERM and SIGKILL included). Our bridge
takes a frame's commands in one request (:func:`batched`), so the browser renders once per drawn frame.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time
import warnings
from contextlib import contextmanager, nullcontext

from dhkit.errors import DHKitError, MissingDependencyError

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
BATCH_COMMAND = b"dhkit_batch"  # our Meshcat bridge's extra request: a list of [type, path, data] commands
NICE = 5  # the Meshcat bridge process runs this much nicer than the control loop that started it


class MeshcatError(DHKitError):
    """The Meshcat server could not be started or reached."""


def require_meshcat():
    try:
        # Meshcat 0.3 imports pyzmq's deprecated ioloop: not our users' concern.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.geometry  # noqa: F401
    except ImportError as exc:  # pragma: no cover - meshcat is a core dependency
        raise MissingDependencyError(f"the Meshcat view needs meshcat ({exc}); pip install meshcat") from exc


def _serve_main(host: str, port: int | None, parent_pid: int) -> None:  # pragma: no cover - child process
    """Entry point of the server process: Meshcat's bridge with its web page bound to ``host`` only."""
    import umsgpack
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class Swallow:
        def send(self, *_args, **_kwargs) -> None:  # the per-command replies of a batch: one reply for all
            pass

    class Bridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            # Meshcat calls app.listen(port) with no address: tornado then binds every interface.
            app.listen = lambda p, **kw: listen(p, address=self.host, **kw)
            return app

        def handle_zmq(self, frames):
            # A frame's commands in one request (BATCH_COMMAND): one round trip, and the browser gets them in
            # one burst, so it renders once per drawn frame instead of on every animation frame.
            if frames[0] != BATCH_COMMAND or len(frames) != 3:
                return super().handle_zmq(frames)
            reply, self.zmq_socket = self.zmq_socket, Swallow()
            try:
                for item in umsgpack.unpackb(frames[2]):
                    super().handle_zmq([bytes(part) for part in item])
            finally:
                self.zmq_socket = reply
            reply.send(b"ok")

    def watchdog() -> None:
        # The parent may die without cleaning up (SIGKILL, crash): we go with it.
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watchdog, daemon=True).start()
    bridge = Bridge(host=host, port=port)
    sys.stdout.write(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}\n")
    sys.stdout.flush()
    try:
        os.nice(NICE)  # the control loop in our parent comes first when the CPU is short
    except OSError:
        pass
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


class MeshcatServer:
    """Meshcat's ZMQ/web server in a child process bound to ``host``; ``close()`` (or exit) stops it.

    The web page is at :attr:`web_url`; the visualizer talks to :attr:`zmq_url`. The child watches
    its parent and exits when the parent is gone, so even a SIGKILL leaves no orphan.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int | None = None, timeout: float = 20.0):
        require_meshcat()
        self.host, self.port = host, port
        if host not in ("127.0.0.1", "localhost", "::1"):
            # Meshcat's page has no authentication: whoever reaches it sees the robot move.
            log.warning("the Meshcat page binds %s: anyone who can reach it can watch", host)
        code = (
            "import sys; from dhkit.viz.meshcat_server import _serve_main; "
            "_serve_main(sys.argv[1], None if sys.argv[2] == '-' else int(sys.argv[2]), int(sys.argv[3]))"
        )
        args = [sys.executable, "-u", "-c", code, host, "-" if port is None else str(port), str(os.getpid())]
        # A session of its own: Ctrl-C in the terminal reaches us, and we stop the server in order.
        self.process = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self.zmq_url, self.web_url = self._read_urls(timeout)
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        log.info("meshcat server pid %d at %s (zmq %s)", self.process.pid, self.web_url, self.zmq_url)

    def _read_urls(self, timeout: float) -> tuple[str, str]:
        found: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        assert self.process.stdout is not None
        while len(found) < 2:
            line = self.process.stdout.readline().decode("utf-8", "replace").strip()
            if "=" in line:
                key, value = line.split("=", 1)
                found[key] = value
            elif self.process.poll() is not None or time.monotonic() > deadline:
                err = self.process.stderr.read().decode("utf-8", "replace") if self.process.stderr else ""
                self.close()
                if "Address already in use" in err or "EADDRINUSE" in err:  # not the child's traceback
                    where = f"port {self.port}" if self.port is not None else "a port Meshcat picked"
                    raise MeshcatError(
                        f"{where} is in use on {self.host}: the Meshcat page cannot listen there; choose another "
                        "port (or none: 7000 or the next free one)"
                    )
                raise MeshcatError(f"the Meshcat server on {self.host} did not start: {err.strip()[-500:]}")
        return found["zmq_url"], found["web_url"]

    def _drain_stderr(self) -> None:
        # Meshcat logs each browser connection to stderr; a full pipe would block it.
        stream = self.process.stderr
        if stream is None:
            return
        for raw in iter(stream.readline, b""):
            log.debug("meshcat: %s", raw.decode("utf-8", "replace").rstrip())

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def close(self) -> None:
        """Stop the server process (SIGTERM, then SIGKILL after a second)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for stream in (self.process.stdout,):
            if stream is not None:
                stream.close()

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def connect_visualizer(zmq_url: str):
    """A ``meshcat.Visualizer`` on an existing server, without Meshcat's prints to stdout.

    On our own server (:class:`MeshcatServer`) ``batched(vis)`` sends a frame's commands as one request."""
    require_meshcat()
    import meshcat
    import umsgpack
    from meshcat.visualizer import ViewerWindow

    class QuietWindow(ViewerWindow):
        def __init__(self, url: str):  # ViewerWindow.__init__ prints the URL: the CLI does that
            self.server_proc, self.zmq_url = None, url
            self.connect_zmq()
            self.web_url = self.request_web_url()
            self.connect_zmq()  # Meshcat: a reconnect after the URL request keeps the receiver working
            self._batch: list | None = None
            # our bridge answers an empty batch "ok"; Meshcat's own says the command is unknown
            self.zmq_socket.send_multipart([BATCH_COMMAND, b"", umsgpack.packb([])])
            self.can_batch = self.zmq_socket.recv() == b"ok"

        def send(self, command):
            if self._batch is None:
                return super().send(command)
            data = command.lower()
            self._batch.append([data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)])

        @contextmanager
        def batch(self):
            if not self.can_batch or self._batch is not None:
                yield
                return
            self._batch = []
            try:
                yield
            finally:
                items, self._batch = self._batch, None
                if items:
                    self.zmq_socket.send_multipart([BATCH_COMMAND, b"", umsgpack.packb(items)])
                    self.zmq_socket.recv()

    return meshcat.Visualizer(window=QuietWindow(zmq_url))


def batched(vis):
    """A context in which ``vis``'s commands go out together at its end (when its server can take them)."""
    batch = getattr(getattr(vis, "window", None), "batch", None)
    return batch() if batch is not None else nullcontext()


__all__ = ["DEFAULT_HOST", "MeshcatError", "MeshcatServer", "batched", "connect_visualizer", "require_meshcat"]
