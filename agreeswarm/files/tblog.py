"""TensorBoard event files of a run (``--tensorboard``): ``tensorboard --logdir runs``
shows every run folder side by side.

Each episode is one event at step e, holding a scalar for each column of curve.csv
(``com_displacement``, ``reward_used``, ``alpha``, ``beta``, ``agreement_rounds``) and,
in the swarm, ``step_ms``. Every ``image_every`` episodes the end configuration is an
image, ``end_configuration``.

tensorboardX (the ``tb`` extra) gives the protocol buffers: the file's header, the
images, and the reference each scalar event is checked against in the tests. The
scalar events themselves are encoded a block at a time by compiled code
(``encode_scalars``), bytes identical to tensorboardX's: through its protocol buffers
and framing an event takes far longer (docs/benchmarks.md, "TensorBoard's parts").
Records are framed as TensorBoard reads them: length, masked CRC-32C of it, data,
masked CRC-32C of that.
"""
from __future__ import annotations

import os
import socket
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit

from .run_files import IMAGE_EVERY

TAGS = ("com_displacement", "reward_used", "alpha", "beta", "agreement_rounds")
SWARM_TAGS = TAGS + ("step_ms",)
IMAGE_TAG = "end_configuration"
FLUSH_EVERY = 2.0  # seconds: what TensorBoard sees of a live run lags by this much
CELL = 6  # pixels a cell, in the images


class TensorBoardError(RuntimeError):
    """--tensorboard cannot be used; the message says how to make it work."""


def require() -> None:
    """tensorboardX is there, or a TensorBoardError saying how to install it."""
    try:
        import tensorboardX.proto.event_pb2  # noqa: F401
    except ImportError:
        raise TensorBoardError("--tensorboard needs tensorboardX: "
                               "pip install 'agreeswarm[tb]'") from None


def _crc_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint32)
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1  # Castagnoli, reflected
        table[n] = c
    return table


CRC_TABLE = _crc_table()


@njit(cache=True)
def _masked_crc(data, start, stop, table):
    crc = np.uint32(0xFFFFFFFF)
    for k in range(start, stop):
        crc = table[(crc ^ data[k]) & 0xFF] ^ (crc >> np.uint32(8))
    crc = crc ^ np.uint32(0xFFFFFFFF)
    return ((crc >> np.uint32(15)) | (crc << np.uint32(17))) + np.uint32(0xA282EAD8)


@njit(cache=True)
def _put_u32(out, p, v):
    for k in range(4):
        out[p + k] = (v >> np.uint32(8 * k)) & np.uint32(0xFF)


@njit(cache=True)
def _varint(out, p, v):
    while v >= 128:
        out[p] = (v & 127) | 128
        v >>= 7
        p += 1
    out[p] = v
    return p + 1


@njit(cache=True)
def _frame(out, p, body_len, table):
    """The record header of the body at out[p + 12: p + 12 + body_len], and its CRC;
    the position after the record."""
    for k in range(8):
        out[p + k] = (body_len >> (8 * k)) & 0xFF
    _put_u32(out, p + 8, _masked_crc(out, p, p + 8, table))
    end = p + 12 + body_len
    _put_u32(out, end, _masked_crc(out, p + 12, end, table))
    return end + 4


@njit(cache=True)
def _encode(steps, wall, values, template, holes, table, out):
    """Records of Event(wall_time, step, summary) for each row; bytes written."""
    p = 0
    size = len(template)
    for b in range(len(steps)):
        q = p + 12
        out[q] = 0x09  # wall_time: double, field 1
        out[q + 1:q + 9] = wall[b]
        q += 9
        if steps[b]:  # proto3 leaves out a field at its default (step 0)
            out[q] = 0x10  # step: varint, field 2
            q = _varint(out, q + 1, steps[b])
        out[q] = 0x2A  # summary: message, field 5
        q = _varint(out, q + 1, size)
        out[q:q + size] = template
        for k in range(len(holes)):
            out[q + holes[k]:q + holes[k] + 4] = values[b, k]
        p = _frame(out, p, q + size - p - 12, table)
    return p


@lru_cache(maxsize=8)
def summary_template(tags: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Summary(value=[Value(tag, simple_value=0) for tag]) as bytes, and where each
    simple_value's 4 bytes go."""
    out, holes = bytearray(), []
    for tag in tags:
        t = tag.encode()
        if len(t) > 100:  # each length below is one byte of varint
            raise ValueError(f"a tag of {len(t)} bytes: at most 100")
        value = bytes([0x0A, len(t)]) + t + b"\x15"  # tag: field 1; simple_value: field 2
        out += bytes([0x0A, len(value) + 4]) + value
        holes.append(len(out))
        out += b"\0\0\0\0"
    return np.frombuffer(bytes(out), np.uint8).copy(), np.array(holes, dtype=np.int64)


def encode_scalars(tags, steps, wall, columns) -> bytes:
    """Framed records: one event per step, with a scalar for each tag (``columns[k]``
    holds tag k's values, one per step)."""
    template, holes = summary_template(tuple(tags))
    steps = np.asarray(steps, dtype=np.int64)
    b = len(steps)
    wall_b = np.ascontiguousarray(np.broadcast_to(np.asarray(wall, "<f8"), (b,))).view(np.uint8)
    vals = np.ascontiguousarray(np.column_stack([np.asarray(c, dtype="<f4") for c in columns]))
    out = np.empty(b * (48 + len(template)), dtype=np.uint8)  # framing, and varints
    n = _encode(steps, wall_b.reshape(b, 8), vals.view(np.uint8).reshape(b, len(holes), 4),
                template, holes, CRC_TABLE, out)
    return out[:n].tobytes()


def frame(data: bytes) -> bytes:
    """One record of ``data``, framed."""
    out = np.zeros(len(data) + 16, dtype=np.uint8)
    out[12:12 + len(data)] = np.frombuffer(data, np.uint8)
    _frame(out, 0, len(data), CRC_TABLE)
    return out.tobytes()


def lattice_image(pos: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """An RGB picture (uint8, H x W x 3) of a configuration: modules blue, the wall
    grey, the start rectangle's columns marked on the wall."""
    pos = np.asarray(pos)
    w, h = shape
    x0, x1 = min(-1, int(pos[:, 0].min())), max(w, int(pos[:, 0].max()) + 1)
    y1 = max(h, int(pos[:, 1].max()) + 1)
    img = np.full((y1 + 2, x1 - x0 + 1, 3), 255, dtype=np.uint8)
    img[-1] = (150, 150, 150)  # the wall, y = -1
    img[-1, -x0:-x0 + w] = (110, 110, 110)
    for x, y in pos:
        img[y1 - y, x - x0] = (60, 110, 190)
    big = np.repeat(np.repeat(img, CELL, axis=0), CELL, axis=1)
    big[::CELL, :] = big[:, ::CELL] = 225  # the cells' borders
    return big


class EventWriter:
    """One event file in ``folder``, written as a run goes. ``first``: the episode it
    starts at; a resumed run starts with a SessionLog START there, so that TensorBoard
    drops the earlier file's episodes from ``first`` on (they run again)."""

    def __init__(self, folder: Path, tags=TAGS, shape=(5, 3), image_every: int = IMAGE_EVERY,
                 first: int = 0):
        require()
        from tensorboardX.proto import event_pb2
        self.pb, self.tags, self.shape, self.image_every = event_pb2, tuple(tags), shape, \
            image_every
        self.path = Path(folder) / (f"events.out.tfevents.{int(time.time())}."
                                    f"{socket.gethostname()}.{os.getpid()}.0")
        self.f = open(self.path, "ab")
        self.flushed = time.monotonic()
        self._event(file_version="brain.Event:2")
        if first:
            self._event(step=first, session_log=event_pb2.SessionLog(
                status=event_pb2.SessionLog.START))

    def _event(self, **fields) -> None:
        self.f.write(frame(self.pb.Event(wall_time=time.time(), **fields).SerializeToString()))

    def episodes(self, first: int, columns, finals=None) -> None:
        """Episodes first, first + 1, ...: ``columns`` in the order of ``tags``; ``finals``
        (B, N, 2), their end configurations, for the images."""
        b = len(columns[0])
        self.f.write(encode_scalars(self.tags, np.arange(first, first + b), time.time(),
                                    columns))
        if finals is not None and self.image_every:
            for k in range(b):
                if (first + k + 1) % self.image_every == 0:
                    self.image(first + k, finals[k])
        if time.monotonic() - self.flushed > FLUSH_EVERY:
            self.flush()

    def image(self, step: int, pos: np.ndarray) -> None:
        from tensorboardX.summary import image
        self._event(step=step, summary=image(IMAGE_TAG, lattice_image(pos, self.shape),
                                             dataformats="HWC"))

    def flush(self) -> None:
        self.f.flush()
        self.flushed = time.monotonic()

    def close(self) -> None:
        self.f.close()
