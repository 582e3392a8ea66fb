"""Reading a Rerun recording back, against the files a run writes: curve.csv, and
trace.jsonl at every step the recording drew."""
from __future__ import annotations

import numpy as np

from agreeswarm.files.outputs import CURVE_COLUMNS, read_curve, read_trace, smooth
from agreeswarm.files.rerunlog import NO_ACTION, START, read  # noqa: F401 (read: for the tests)


def scalars(rows: dict, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(episodes, values) of a scalar entity."""
    r = rows[entity]
    return r["episode"], np.array([v[0] for v in r["scalars"]], dtype=float)


def frames(rows: dict, timeline: str = "episode") -> dict:
    """(e, t) -> (boxes' centres, their classes, the CoM, the moves' origins, vectors)."""
    m, com, mv = rows["lattice/modules"], rows["lattice/com"], rows["lattice/moves"]
    steps = m["step"]
    assert len(set(steps.tolist())) == len(steps), "a step recorded twice"
    assert (com["step"] == steps).all() and (mv["step"] == steps).all()
    e = m[timeline]
    out = {}
    for k in range(len(steps)):
        out[(int(e[k]), int(steps[k]))] = (np.array(m["centers"][k]), np.array(m["class_ids"][k]),
                                           np.array(com["positions"][k][0]),
                                           np.array(mv["origins"][k]).reshape(-1, 2),
                                           np.array(mv["vectors"][k]).reshape(-1, 2))
    return out


def check_curve(rows: dict, out, swarm: bool = False) -> int:
    """Every column of curve.csv, episode for episode, and its 100-episode mean; the
    episodes' count."""
    curve = read_curve(out / "curve.csv")
    n = len(curve["episode"])
    for col in CURVE_COLUMNS[1:]:
        e, v = scalars(rows, f"curve/{col}")
        assert (e == np.arange(n)).all(), col
        assert np.array_equal(v, curve[col]), col
    assert np.allclose(scalars(rows, "curve/com_mean100")[1], smooth(curve["com_displacement"]))
    if swarm:
        e, ms = scalars(rows, "curve/step_ms")
        assert (e == np.arange(n)).all() and (ms > 0).all()
    return n


def check_lattice(rows: dict, trace_path, steps: int, episodes: set[int]) -> int:
    """The lattice drawn in ``episodes``, every step of each as trace.jsonl has it:
    the boxes at the modules' cells, coloured by the action that led there, the CoM, the
    moves made. The frames checked."""
    got = frames(rows)
    assert {e for e, _ in got} == episodes
    at, ends = {}, {}
    for r in read_trace(trace_path):
        (ends if r.get("end") else at)[(r["episode"], r.get("t"))] = r
    checked = 0
    for (e, step), (centres, cls, com, origins, vectors) in sorted(got.items()):
        t = step - e * (steps + 1)
        assert 0 <= t <= steps
        pos = np.array(at[(e, t)]["positions"] if t < steps else ends[(e, None)]["positions"])
        assert np.array_equal(centres, pos), (e, t)
        assert np.allclose(com, pos.mean(axis=0))
        if t == 0:
            assert (cls == START).all() and len(origins) == 0
        else:
            before = at[(e, t - 1)]
            acts = np.array(before["actions"])
            assert np.array_equal(cls, np.where(acts < 0, NO_ACTION, acts)), (e, t)
            moved = np.array(before["moved"])
            prev = np.array(before["positions"])
            assert np.array_equal(origins, prev[moved]), (e, t)
            assert np.array_equal(vectors, pos[moved] - prev[moved]), (e, t)
        checked += 1
    assert checked == len(episodes) * (steps + 1)
    return checked
