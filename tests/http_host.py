"""An HTTP server on 127.0.0.1 for the fetch tests: serves files from memory, honours Range requests, and cuts
a chosen download off halfway once; the real YCB host is never asked."""

from __future__ import annotations

import contextlib
import io
import tarfile
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import trimesh


def ycb_tgz(name: str, texture: bytes = b"x") -> bytes:
    """A google_16k archive as the YCB host lays it out, holding a real (box) mesh and a texture."""
    obj = trimesh.creation.box((0.05, 0.07, 0.02)).export(file_type="obj").encode()
    buf = io.BytesIO()
    files = ((f"{name}/google_16k/textured.obj", obj), (f"{name}/google_16k/texture_map.png", texture))
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for rel, data in files:
            info = tarfile.TarInfo(rel)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


class Host:
    """What the server serves, which paths it cuts off once halfway, and the Range headers it was sent."""

    def __init__(self) -> None:
        self.files: dict[str, bytes] = {}
        self.cut_once: set[str] = set()
        self.ranges: list[str | None] = []


@contextlib.contextmanager
def serving() -> Iterator[tuple[Host, str]]:
    """A server on 127.0.0.1 (a free port) and the base URL of its /data/ folder."""
    state = Host()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:  # quiet
            pass

        def do_GET(self) -> None:
            data = state.files.get(self.path)
            if data is None:
                self.send_error(404)
                return
            state.ranges.append(self.headers.get("Range"))
            start = int(self.headers["Range"].split("=")[1].rstrip("-")) if self.headers.get("Range") else 0
            self.send_response(206 if start else 200)
            self.send_header("Content-Length", str(len(data) - start))
            self.end_headers()
            if self.path in state.cut_once:  # half the body, then the connection drops
                state.cut_once.discard(self.path)
                self.wfile.write(data[start : start + (len(data) - start) // 2])
                self.wfile.flush()
                self.close_connection = True
                return
            self.wfile.write(data[start:])

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield state, f"http://127.0.0.1:{server.server_address[1]}/data/"
    finally:
        server.shutdown()
        server.server_close()
