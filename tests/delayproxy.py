"""A TCP proxy that delays each direction by a set time: a slow network path on loopback.

The kernel here has no ``netem``, so a path is emulated in user space: every chunk read from
one side is written to the other ``delay`` seconds after it was read, in order (a constant
propagation delay; no bandwidth limit, no loss). A page opened through the proxy's port has
that port's origin: the server must allow it (``allowed_origins``, ``--allow-origin``).

    with DelayProxy(target_port, delay=0.05) as proxy:   # 50 ms each way: a 100 ms round trip
        page.goto(f"http://127.0.0.1:{proxy.port}/p/{token}")
"""

from __future__ import annotations

import asyncio
import threading
import time


class DelayProxy:
    """Listens on ``port`` (0: any free one) and forwards to ``127.0.0.1:target`` in a thread of its own."""

    def __init__(self, target: int, delay: float, port: int = 0) -> None:
        self.target, self.delay, self.port = target, float(delay), port
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"delay-proxy-{delay}", daemon=True)
        self._server: asyncio.AbstractServer | None = None
        self._tasks: set[asyncio.Task] = set()

    def __enter__(self) -> "DelayProxy":
        self._thread.start()
        if not self._ready.wait(10):
            raise RuntimeError("the delay proxy did not start")
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.create_task, self._shutdown())
            self._thread.join(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._server = self._loop.run_until_complete(asyncio.start_server(self._accept, "127.0.0.1", self.port))
        self.port = self._server.sockets[0].getsockname()[1]
        self._ready.set()
        self._loop.run_forever()
        self._loop.close()

    async def _shutdown(self) -> None:
        self._server.close()
        for t in list(self._tasks):
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._loop.stop()

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.target)
        except OSError:
            writer.close()
            return
        for a, b in ((reader, up_w), (up_r, writer)):
            task = asyncio.get_running_loop().create_task(self._pipe(a, b))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _pipe(self, src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        """Read chunks as they come; a second task writes each one ``delay`` after its read."""
        queue: asyncio.Queue = asyncio.Queue()

        async def deliver() -> None:
            while True:
                due, data = await queue.get()
                if data is None:
                    break
                wait = due - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                dst.write(data)
                await dst.drain()
            dst.close()

        out = asyncio.get_running_loop().create_task(deliver())
        try:
            while data := await src.read(65536):
                queue.put_nowait((time.monotonic() + self.delay, data))
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            queue.put_nowait((time.monotonic() + self.delay, None))
            try:
                await out
            except (ConnectionError, asyncio.CancelledError):
                pass
