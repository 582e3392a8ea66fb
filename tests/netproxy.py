"""A proxy that delays what it carries: the delay and jitter of a real link, for the tests'
network bed (this kernel has no netem).

    python netproxy.py --proto tcp|udp --listen HOST:PORT --to HOST:PORT --delay S --jitter S

Every chunk (TCP) or datagram (UDP), each way, is held ``delay`` plus a uniform draw in
``[-jitter, +jitter]`` seconds. A TCP stream keeps its order (a chunk never overtakes
the one before); UDP datagrams may arrive out of order, as on a real network. It prints
``ready`` once it listens.
"""
from __future__ import annotations

import argparse
import asyncio
import random
import time


def hold(delay: float, jitter: float) -> float:
    return max(0.0, delay + random.uniform(-jitter, jitter))


async def tcp(args) -> None:
    up_host, up_port = args.to.rsplit(":", 1)

    async def pump(reader, writer, delay, jitter):
        loop = asyncio.get_running_loop()
        last = 0.0
        queue: asyncio.Queue = asyncio.Queue()

        async def deliver():
            while True:
                at, data = await queue.get()
                if data is None:
                    break
                wait = at - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                writer.write(data)
                await writer.drain()
            writer.close()

        task = asyncio.create_task(deliver())
        try:
            while data := await reader.read(65536):
                last = max(last, loop.time() + hold(delay, jitter))  # in order
                queue.put_nowait((last, data))
        except ConnectionError:
            pass
        queue.put_nowait((0.0, None))
        await task

    async def serve(reader, writer):
        try:
            up_reader, up_writer = await asyncio.open_connection(up_host, int(up_port))
        except OSError:
            writer.close()
            return
        await asyncio.gather(pump(reader, up_writer, args.delay, args.jitter),
                             pump(up_reader, writer, args.delay, args.jitter),
                             return_exceptions=True)

    host, port = args.listen.rsplit(":", 1)
    server = await asyncio.start_server(serve, host, int(port))
    print("ready", flush=True)
    async with server:
        await server.serve_forever()


async def udp(args) -> None:
    loop = asyncio.get_running_loop()
    up = args.to.rsplit(":", 1)
    up = (up[0], int(up[1]))
    clients: dict = {}  # client address -> the task that opens its upstream transport

    class Upstream(asyncio.DatagramProtocol):
        def __init__(self, client):
            self.client = client

        def datagram_received(self, data, addr):
            loop.call_later(hold(args.delay, args.jitter), front.sendto, data, self.client)

    class Front(asyncio.DatagramProtocol):
        def datagram_received(self, data, addr):
            loop.create_task(forward(data, addr))

    async def forward(data, addr):
        # one upstream socket a client, even for datagrams that come while it opens (two
        # would look like two clients, or a migrating one, to a QUIC server)
        opening = clients.get(addr)
        if opening is None:
            opening = clients[addr] = loop.create_task(loop.create_datagram_endpoint(
                lambda: Upstream(addr), remote_addr=up))
        t, _ = await opening
        loop.call_later(hold(args.delay, args.jitter), t.sendto, data)

    host, port = args.listen.rsplit(":", 1)
    front, _ = await loop.create_datagram_endpoint(Front, local_addr=(host, int(port)))
    print("ready", flush=True)
    await asyncio.Event().wait()


def main() -> None:
    p = argparse.ArgumentParser(description="a delaying proxy for the network bed")
    p.add_argument("--proto", choices=("tcp", "udp"), default="tcp")
    p.add_argument("--listen", required=True)
    p.add_argument("--to", required=True)
    p.add_argument("--delay", type=float, default=0.0)
    p.add_argument("--jitter", type=float, default=0.0)
    args = p.parse_args()
    random.seed(time.time_ns())
    asyncio.run(tcp(args) if args.proto == "tcp" else udp(args))


if __name__ == "__main__":
    main()
