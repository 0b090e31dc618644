"""A TCP proxy that delays each direction by a set time: a slow network path on loopback.

The kernel here has no ``netem``, so a path is emulated in user space: every chunk read from
one side is written to the other ``delay`` seconds after it was read, in order (a constant
propagation delay; no bandwidth limit, no loss). It runs in a process of its own, so that its
timing does not wait for the GIL of the test process (which also runs the server and
Playwright). A page opened through the proxy's port has that port's origin: the server must
allow it (``allowed_origins``, ``--allow-origin``).

    with DelayProxy(target_port, delay=0.05, port=free_port()) as proxy:   # 2 x 50 ms: a 100 ms round trip
        page.goto(f"http://127.0.0.1:{proxy.port}/p/{token}")

    python tests/delayproxy.py --target 8000 --delay 0.05 --port 8050     # by hand
"""

from __future__ import annotations

import argparse
import asyncio
import subprocess
import sys
import time


class DelayProxy:
    """``127.0.0.1:port`` (0: any free port) forwarded to ``127.0.0.1:target``, ``delay`` s each way."""

    def __init__(self, target: int, delay: float, port: int = 0) -> None:
        self.target, self.delay, self.port = int(target), float(delay), int(port)
        self._proc: subprocess.Popen | None = None

    def __enter__(self) -> "DelayProxy":
        self._proc = subprocess.Popen([sys.executable, __file__, "--target", str(self.target), "--delay",
                                       str(self.delay), "--port", str(self.port)], stdout=subprocess.PIPE, text=True)
        line = self._proc.stdout.readline()
        if not line.startswith("listening "):
            self.close()
            raise RuntimeError(f"the delay proxy did not start (it said {line!r})")
        self.port = int(line.split()[1])
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(10)
        if self._proc is not None and self._proc.stdout:
            self._proc.stdout.close()


async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter, delay: float) -> None:
    """Read chunks as they come; a second task writes each one ``delay`` after its read."""
    queue: asyncio.Queue = asyncio.Queue()

    async def deliver() -> None:
        while True:
            due, data = await queue.get()
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            if data is None:
                break
            dst.write(data)
            await dst.drain()
        dst.close()

    out = asyncio.get_running_loop().create_task(deliver())
    try:
        while data := await src.read(65536):
            queue.put_nowait((time.monotonic() + delay, data))
    except ConnectionError:
        pass
    finally:
        queue.put_nowait((time.monotonic() + delay, None))
        try:
            await out
        except ConnectionError:
            pass


async def serve(target: int, delay: float, port: int) -> None:
    async def accept(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", target)
        except OSError:
            writer.close()
            return
        await asyncio.gather(_pipe(reader, up_w, delay), _pipe(up_r, writer, delay), return_exceptions=True)

    server = await asyncio.start_server(accept, "127.0.0.1", port)
    print(f"listening {server.sockets[0].getsockname()[1]}", flush=True)
    async with server:
        await server.serve_forever()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="a TCP proxy delaying each direction (tests/delayproxy.py)")
    ap.add_argument("--target", type=int, required=True)
    ap.add_argument("--delay", type=float, required=True, help="s each way")
    ap.add_argument("--port", type=int, default=0)
    args = ap.parse_args()
    try:
        asyncio.run(serve(args.target, args.delay, args.port))
    except KeyboardInterrupt:
        pass
