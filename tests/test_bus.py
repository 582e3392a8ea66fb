"""The wire, without a swarm: keys, the msgpack schema and its checks, the zenoh-cli
decoder, the access list and the docs, all read from the one table of kinds; a
throw-away kind added to that table shows up in each."""
import json
import re
from pathlib import Path

import msgpack
import pytest

from agreeswarm import bus
from agreeswarm.bus import security
from agreeswarm.bus import BadMessage, Keys, decode, encode, kinds
from agreeswarm.bus.schema import markdown

RUN = "0123456789abcdef"


def test_keys_name_each_kind_and_parse_back():
    k = Keys("lab")
    assert k.of("obs", dst=3) == "swarm/lab/module/3/obs"
    assert k.of("agree", dst=4, src=7) == "swarm/lab/module/4/agree/7"
    assert k.of("act", src=2) == "swarm/lab/world/act/2"
    assert k.parse(k.of("obs", dst=3)) == ("obs", "3", None)
    assert k.parse(k.of("agree", dst=4, src=7)) == ("agree", "4", 7)
    assert k.parse(k.of("relay", dst=4, src=7)) == ("relay", "4", 7)
    assert k.parse(k.of("hello")) == ("hello", "*", None)
    assert k.parse(k.of("counts", src=5)) == ("counts", "*", 5)
    assert k.parse(k.of("done", src=9)) == ("done", "world", 9)
    assert k.parse(k.config) == ("config", "world", None)
    assert k.module_of_token(k.alive_module(12)) == 12 and k.module_of_token(k.alive_world) is None
    for key in ("swarm/other/world/act/1", "swarm/lab/world/act/x", "swarm/lab/world/nope/1",
                "swarm/lab/world/agree/1", "swarm/lab/module/3/agreed",
                "swarm/lab/module/3/obs/extra", "swarm/lab/module/3/agree", "swarm/lab/**"):
        with pytest.raises(BadMessage):
            k.parse(key)
    with pytest.raises(ValueError):
        Keys("a/b")


def test_every_kind_round_trips():
    samples = {
        "obs": dict(e=1, g=0, t=2, o=255, dx=-1, missed=False, links=[0, 4]),
        "end": dict(e=1, g=2, R=2.0, mean=None, dx=0, missed=True, links=[-1, 2, -1, 3]),
        "agree": dict(src=2, e=0, g=0, stage="end", t=8, round=3, phase=0, R=0.5,
                      rows=bytes([3, 9]), vals=b"\0" * 160, quiet=b"\x05"),
        "relay": dict(src=2, e=0, g=1, round=1, complete=False, have=b"\x04", ids=[1, 2],
                      Rs=[1.0, 0.0], ws=[3.0, 2.0], cells=[b"", b""], tallies=[b"", b""],
                      sigs=[b"", bytes(64)]),
        "act": dict(src=1, e=0, g=0, t=0, a=8),
        "done": dict(src=1, e=0, g=0, R=0.5, rounds=12),
        "hello": dict(e=3, g=1),
        "ready": dict(src=1, e=3, g=1, heard=[0, 2], cause=""),
    }
    keys = Keys("x")
    for kind, fields in samples.items():
        msg = decode(kind, encode(kind, RUN, **fields), RUN, 6, fields.get("src"))
        assert {k: getattr(msg, k) for k in fields} == fields
        key = keys.of(kind, **{k: v for k, v in (("dst", 0), ("src", fields.get("src")))
                               if f"<{k}>" in kinds.kind(kind).key})
        shown = json.loads(bus.zenoh_cli_decoder(key, encode(kind, RUN, **fields)))
        assert shown["kind"] == kind and "error" not in shown, shown  # zenoh-cli can show it


def pack(kind, run, **fields):
    """A payload in the wire's layout with the fields given (junk: some left out, some
    extra, some of the wrong type)."""
    values = [bus.PROTOCOL, run]
    for name in (f.name for f in kinds.kind(kind).fields):
        if name in fields:
            values.append(fields.pop(name))
        else:
            break
    return msgpack.packb([*values, *fields.values()])


@pytest.mark.parametrize("kind,payload,why", [
    ("act", b"\xc1", "not msgpack"),
    ("act", msgpack.packb({"v": 4}), "not a msgpack array"),
    ("act", msgpack.packb([99, RUN]), "protocol version"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0), "missing field 'a'"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=True), "field 'a' must be int"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=9), "outside 0..8"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=-1), "outside 0..8"),
    ("act", pack("act", RUN, src=2, e=0, g=0, t=0, a=1), "does not match the key"),
    ("act", pack("act", RUN, src=1, e=-1, g=0, t=0, a=1), "negative"),
    ("act", pack("act", "other", src=1, e=0, g=0, t=0, a=1), "another run"),
    ("act", pack("act", RUN, src=1, e=0, g=0, t=0, a=1, x=1), "unknown field"),
    ("done", pack("done", RUN, src=1, e=0, g=0, R=float("nan"), rounds=0), "field 'R' must be float"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=256, dx=0, missed=False, links=[]),
     "outside 0..255"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=1, dx=0, missed=False, links=list(range(9))),
     "at most 8"),
    ("obs", pack("obs", RUN, e=0, g=0, t=0, o=1, dx=0, missed=False, links=[9]),
     "not a module id"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.0,
                     rows=bytes([1]), vals=b"\0" * 8, quiet=b""), "vals holds"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.0,
                     rows=bytes([5, 2]), vals=b"\0" * 160, quiet=b""), "ascending"),
    ("agree", pack("agree", RUN, src=1, e=0, g=0, stage="later", t=8, round=1, phase=0, R=0.0,
                     rows=b"", vals=b"", quiet=b""), "stage"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0, 2],
                     Rs=[1.0], ws=[1.0], cells=[b""], tallies=[b""], sigs=[b""]), "lists of one length"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[2, 0],
                     Rs=[1.0, 1.0], ws=[1.0, 1.0], cells=[b"", b""], tallies=[b"", b""],
                     sigs=[b"", b""]),
     "ascending"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0],
                     Rs=[1.0], ws=[0.0], cells=[b""], tallies=[b""], sigs=[b""]), "not positive"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0],
                     Rs=[1.0], ws=[1.0], cells=[b""], tallies=[b""], sigs=[b"x"]), "64 bytes"),
    ("counts", pack("counts", RUN, src=1, e=0, g=0, cells=b"\x05\x00", tallies=b"\x01\x00\x00"),
     "2 a cell, and 1, 2 or 4 a tally"),
    ("counts", pack("counts", RUN, src=1, e=0, g=0, cells=b"\x05\x00\x02\x00",
                    tallies=bytes(8)), "ascending"),
    ("counts", pack("counts", RUN, src=1, e=0, g=0, cells=(2304).to_bytes(2, "little"),
                    tallies=(1).to_bytes(4, "little")), "below 2304"),
    ("counts", pack("counts", RUN, src=1, e=0, g=0, cells=b"\x05\x00", tallies=bytes(1)),
     "a tally of 0"),
    ("relay", pack("relay", RUN, src=1, e=0, g=0, round=1, complete=True, have=b"", ids=[0],
                     Rs=[1.0], ws=[1.0], cells=[b"\x07\x00"], tallies=[b""], sigs=[b""]),
     "2 a cell, and 1, 2 or 4 a tally"),
    ("consensus", pack("consensus", RUN, src=1, e=0, g=0, degree=2,
                       theta=bytes(8 * 2303)), "256 x 9 float64"),
    ("consensus", pack("consensus", RUN, src=1, e=0, g=0, degree=2,
                       theta=bytes(8 * 2303) + b"\x00" * 6 + b"\xf0\x7f"), "not finite"),
    ("consensus", pack("consensus", RUN, src=1, e=0, g=0, degree=9, theta=bytes(8 * 2304)),
     "neighbours 9 outside 0..8"),
])
def test_malformed_payloads_are_refused_with_the_reason(kind, payload, why):
    with pytest.raises(BadMessage, match=why):
        decode(kind, payload, RUN, 6, 1 if kinds.kind(kind).sent_by_module else None)


def test_decoder_prints_one_json_line():
    out = bus.zenoh_cli_decoder("swarm/x/world/act/1", encode("act", RUN, src=1, e=0, g=0, t=3, a=4))
    assert "\n" not in out
    assert json.loads(out) == {"kind": "act", "v": bus.PROTOCOL, "run": RUN, "src": 1, "e": 0,
                               "g": 0, "t": 3, "a": 4}
    msg = json.loads(bus.zenoh_cli_decoder(
        "swarm/x/module/2/agree/1",
        encode("agree", RUN, src=1, e=0, g=0, stage="end", t=8, round=1, phase=0, R=0.5,
               rows=bytes([7]), vals=bytes(80), quiet=b"\x01")))
    assert msg["rows"] == [7] and msg["vals"] == [[0.0] * 10] and msg["quiet"][0] == 1
    bad = json.loads(bus.zenoh_cli_decoder("swarm/x/world/act/1", b"\xc1"))
    assert bad["kind"] == "act" and "not msgpack" in bad["error"]


def test_decoder_is_registered_for_zenoh_cli():
    from importlib.metadata import entry_points
    (ep,) = [e for e in entry_points(group="zenoh_cli.codecs.decoders") if e.name == "swarm"]
    assert ep.load() is bus.zenoh_cli_decoder


@pytest.fixture
def wave():
    """A throw-away kind, module to module, added to the one table and taken out after."""
    k = kinds.Kind("wave", "module/<dst>/wave/<src>",
                   (kinds.SRC, kinds.E, kinds.G, kinds.Field("n", kinds.COUNT, "waves so far")),
                   "a test's kind")
    kinds.register(k)
    yield k
    del kinds.TABLE["wave"]
    kinds.version[0] += 1


def test_a_new_kind_in_the_table_is_parsed_checked_decoded_guarded_and_documented(wave):
    k = Keys("lab")
    key = k.of("wave", dst=2, src=5)
    assert key == "swarm/lab/module/2/wave/5"
    assert k.parse(key) == ("wave", "2", 5)  # the parser
    good = encode("wave", RUN, src=5, e=1, g=0, n=3)
    assert decode("wave", good, RUN, 6, 5).n == 3
    with pytest.raises(BadMessage, match="field 'n' is negative"):  # the checks
        decode("wave", encode("wave", RUN, src=5, e=1, g=0, n=-1), RUN, 6, 5)
    with pytest.raises(BadMessage, match="does not match the key"):
        decode("wave", good, RUN, 6, 4)
    shown = json.loads(bus.zenoh_cli_decoder(key, good))  # the zenoh-cli decoder
    assert shown == {"kind": "wave", "v": bus.PROTOCOL, "run": RUN, "src": 5, "e": 1, "g": 0,
                     "n": 3}
    doc = markdown()  # the docs' tables
    assert "| `wave` | `module/<dst>/wave/<src>` | module <src> | module <dst> |" in doc
    assert "| `wave` | 5 | `n` | int >= 0 | waves so far |" in doc
    acl = security.access_list("lab", 6)  # the router's access list
    rules = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    assert "swarm/lab/module/*/wave/5" in rules["module-5-ingress-0"]
    assert not any("/wave/5" in x for x in rules["module-4-ingress-0"])
    assert "swarm/lab/module/2/wave/*" in rules["module-2-egress-0"]


def test_the_protocol_reference_shows_the_table_of_kinds_as_it_is():
    """docs/protocol.md holds ``python -m agreeswarm.bus``'s tables, unedited."""
    text = (Path(__file__).parent.parent / "docs" / "protocol.md").read_text()
    m = re.search(r"<!-- kinds: begin.*?-->\n(.*?)<!-- kinds: end -->", text, re.S)
    assert m, "docs/protocol.md has no kinds: begin/end markers"
    assert m.group(1) == markdown(), "regenerate it with: python -m agreeswarm.bus"


def test_the_access_list_lets_each_module_speak_only_as_itself():
    acl = security.access_list("lab", 3)
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    m1 = rules["module-1-ingress-0"]
    assert m1["messages"] == ["put", "delete"]
    assert set(m1["key_exprs"]) == {
        f"swarm/lab/{k.key.replace('<dst>', '*').replace('<src>', '1')}"
        for k in kinds.sent_by_modules()}
    world = rules["world-ingress-0"]["key_exprs"]
    assert "swarm/lab/module/*/obs" in world and not any("world/" in x for x in world)


# --- tallies of every width, and every kind's schema by Hypothesis ------------------------

@pytest.mark.parametrize("largest,width", [(1, 1), (0xFF, 1), (0x100, 2), (0xFFFF, 2),
                                           (0x10000, 4), (2**32 - 1, 4)])
def test_the_decoder_shows_tallies_at_their_width(largest, width):
    """A record's tallies are as wide as its largest count: the zenoh-cli decoder reads
    them at that width, with their cells (it read every tally as uint32)."""
    import numpy as np

    from agreeswarm.rules.tallies import CELLS, encode_tallies
    C = np.zeros(CELLS)
    C[[3, 40, 2000]] = [1, largest, 7]
    cells, tallies = encode_tallies(C.reshape(256, 9))
    assert len(tallies) == 3 * width
    shown = json.loads(bus.zenoh_cli_decoder(
        "swarm/x/module/0/counts/1", encode("counts", RUN, src=1, e=0, g=0, cells=cells,
                                            tallies=tallies)))
    assert "error" not in shown, shown
    assert shown["cells"] == [list(divmod(c, 9)) for c in (3, 40, 2000)]
    assert shown["tallies"] == [1, largest, 7]
    relay = json.loads(bus.zenoh_cli_decoder("swarm/x/module/0/relay/1", encode(
        "relay", RUN, src=1, e=0, g=0, round=1, complete=False, have=b"\x03", ids=[0, 1],
        Rs=[1.0, 2.0], ws=[3.0, 1.0], cells=[cells, b""], tallies=[tallies, b""],
        sigs=[b"", b""])))
    assert "error" not in relay and relay["tallies"] == [[1, largest, 7], []], relay


N = 6  # modules of the sampled messages: ids, links and positions are checked against it


def _strategies():
    """A Hypothesis strategy per field type of the table: every value the checks pass."""
    from hypothesis import strategies as st
    K = kinds
    ids = st.integers(0, N - 1)
    floats = st.floats(allow_nan=False, allow_infinity=False)
    return {
        K.INT: st.integers(-2**40, 2**40), K.COUNT: st.integers(0, 2**40),
        K.ROUND: st.integers(1, 2**20), K.ID: ids, K.ACTION: st.integers(0, 8),
        K.OBSERVATION: st.integers(0, 255), K.PHASE: st.integers(0, 7), K.FLOAT: floats,
        K.OPT_FLOAT: st.none() | floats, K.BOOL: st.booleans(), K.STR: st.text(max_size=20),
        K.STAGE: st.sampled_from(K.STAGES),
        K.MAP: st.dictionaries(st.text(max_size=8),  # msgpack's ints: 64 bits at most
                               st.integers(-2**63, 2**63 - 1) | floats | st.text(), max_size=4),
        K.LINKS: st.lists(st.integers(-1, N - 1), max_size=8),
        K.IDS: st.sets(ids).map(sorted), K.FLOATS: st.lists(floats, max_size=6),
        K.WEIGHTS: st.lists(st.floats(1e-300, 1e300), max_size=6),
        K.BITS: st.binary(max_size=4),
        K.POSITIONS: st.binary(min_size=4 * N, max_size=4 * N),
        K.ACTIONS: st.binary(min_size=N, max_size=N),
        K.COUNTS: st.lists(st.integers(0, 2**20), min_size=N, max_size=N),
        K.THETA: st.binary(min_size=8, max_size=8).map(lambda b: b * (256 * 9)),  # small to draw
        K.FINITE_THETA: floats.map(lambda x: __import__("struct").pack("<d", x) * (256 * 9)),
        K.DEGREE: st.integers(0, 8),
        K.SIGS: st.lists(st.sampled_from([b"", bytes(range(64))]), max_size=3),
        K.PUBLIC_KEYS: st.lists(st.binary(min_size=32, max_size=32), max_size=N),
        K.BOOKS: st.dictionaries(st.text(max_size=8), st.integers(0, 99), max_size=3),
    }


def _tallies():
    """(cells, tallies, counts) of a record, its tallies 1, 2 or 4 bytes wide."""
    import numpy as np
    from hypothesis import strategies as st

    from agreeswarm.rules.tallies import CELLS, encode_tallies

    @st.composite
    def record(draw):
        top = draw(st.sampled_from([0xFF, 0xFFFF, 2**32 - 1]))
        cells = sorted(draw(st.sets(st.integers(0, CELLS - 1), max_size=12)))
        counts = [draw(st.integers(1, top)) for _ in cells]
        C = np.zeros(CELLS)
        C[cells] = counts
        return (*encode_tallies(C.reshape(256, 9)), counts)
    return record()


def _rows():
    from hypothesis import strategies as st
    row = st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=10,
                   max_size=10)
    return st.dictionaries(st.integers(0, 255), row, max_size=5).map(
        lambda d: (bytes(sorted(d)), b"".join(
            __import__("struct").pack("<10d", *d[o]) for o in sorted(d))))


def _messages(name: str):
    """(kind, fields, the tallies' counts or None) of kind ``name``."""
    from hypothesis import strategies as st
    by_type = _strategies()

    @st.composite
    def message(draw):
        k = kinds.kind(name)
        names = {f.name for f in k.fields}
        fields = {f.name: draw(by_type[f.type]) for f in k.fields
                  if f.type in by_type and f.name not in {"ids", "Rs", "ws", "sigs"}}
        counts = None
        if "rows" in names:
            fields["rows"], fields["vals"] = draw(_rows())
        if "tallies" in names and "ids" not in names:
            fields["cells"], fields["tallies"], counts = draw(_tallies())
        if "ids" in names:  # a flood's records: one of each list per id
            fields["ids"] = draw(by_type[kinds.IDS])
            recs = [draw(_tallies()) for _ in fields["ids"]]
            fields.update(cells=[r[0] for r in recs], tallies=[r[1] for r in recs],
                          Rs=[draw(by_type[kinds.FLOAT]) for _ in recs],
                          ws=[draw(st.floats(1e-300, 1e300)) for _ in recs],
                          sigs=[draw(st.sampled_from([b"", bytes(64)])) for _ in recs])
            counts = [r[2] for r in recs]
        missing = names - set(fields)
        assert not missing, f"no strategy for {k.name}'s {missing}"
        return k.name, fields, counts
    return message()


@pytest.mark.parametrize("name", list(kinds.TABLE))
def test_every_kind_round_trips_through_the_schema_and_the_decoder(name):
    """Any payload that the checks pass, of each kind and with tallies of every width,
    decodes to what was encoded, and the zenoh-cli decoder shows it with no error and
    its tallies as the counts sent."""
    from hypothesis import HealthCheck, given, settings

    keys = Keys("x")

    @settings(max_examples=40, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_messages(name))
    def check(sample):
        kind, fields, counts = sample
        payload = encode(kind, RUN, **fields)
        msg = decode(kind, payload, RUN, N, fields.get("src"))
        assert {k: getattr(msg, k) for k in fields} == fields
        if kinds.kind(kind).query:
            return  # a queryable's reply has no key of its own to subscribe to
        key = keys.of(kind, **{k: v for k, v in (("dst", 0), ("src", fields.get("src")))
                               if f"<{k}>" in kinds.kind(kind).key})
        shown = json.loads(bus.zenoh_cli_decoder(key, payload))
        assert shown["kind"] == kind and "error" not in shown, shown
        if counts is not None:
            assert shown["tallies"] == counts

    check()
