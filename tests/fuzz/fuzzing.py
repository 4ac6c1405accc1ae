"""What the reader fuzz tests share (docs/fuzzing.md): a TOML writer for generated documents, the values
that break readers (wrong types, NaN and infinities, huge numbers, odd strings), mutations of a valid
document (a value replaced, a key removed, an unknown key added, an entry duplicated), and the property
every reader must keep.

The property: a reader either accepts the input, and then the result validates again (a second reader
takes it), or raises an input error (`input_error = True`, so `landsite` prints it on one line and exits 2)
whose message is one line that starts with the file (or the `--set` option) and names a key. Anything else
raised is a bug; so is a message with a line break, or a file written.
"""
from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[2]

# --------------------------------------------------------------------------
# A TOML writer (the project writes no TOML of its own, and none is in the lock)
# --------------------------------------------------------------------------


def toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (dt.datetime, dt.date, dt.time)):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_string(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def to_toml(doc: dict) -> str:
    """One `"key" = value` line per top-level key, tables inline: any dict tomllib gives back, written so
    tomllib reads the same dict again."""
    return "".join(f"{toml_string(str(k))} = {toml_value(v)}\n" for k, v in doc.items())


# --------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------

HUGE_INTS = st.sampled_from([2**31, 2**53 + 1, 2**63 - 1, 2**63, 2**64, -(2**63) - 1, 10**30, 10**309, -(10**309)])
SPECIAL_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324,
                                  -0.0, 1e-300, 1e300])
plain_text = st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=12)
identifiers = st.from_regex(r"[a-z_][a-z0-9_]{0,14}", fullmatch=True)
WORDS = st.sampled_from(["clear", "blocked", "slope", "rough", "flat", "hills", "heightmap", "box", "cylinder",
                         "ppcp", "exact", "assumptive", "parked_quadrotor", "crate", "rocks", "length", "time",
                         "landed", "", "site1", "s1", "a", "nan", "inf", "true", "1", "[1, 2]"])


def scalars() -> st.SearchStrategy:
    return st.one_of(
        st.integers(-5, 5), st.integers(-(10**6), 10**6), HUGE_INTS,
        st.floats(allow_nan=True, allow_infinity=True), SPECIAL_FLOATS, st.floats(-1e4, 1e4),
        st.booleans(), plain_text, WORDS,
        st.datetimes(min_value=dt.datetime(1, 1, 1), max_value=dt.datetime(9999, 12, 31)), st.dates(),
    )


def nasty_values() -> st.SearchStrategy:
    """Anything a TOML or JSON document may hold where a reader expects one thing."""
    return st.recursive(
        scalars(),
        lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(identifiers, inner, max_size=3)),
        max_leaves=6,
    )


def json_nasty_values() -> st.SearchStrategy:
    """The same for JSON (no dates: the JSON writer has none)."""
    leaves = st.one_of(st.integers(-5, 5), st.integers(-(10**6), 10**6), HUGE_INTS,
                       st.floats(allow_nan=True, allow_infinity=True), SPECIAL_FLOATS, st.floats(-1e4, 1e4),
                       st.booleans(), plain_text, WORDS, st.none())
    return st.recursive(leaves, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(identifiers, inner, max_size=3)),
                        max_leaves=6)


# --------------------------------------------------------------------------
# Mutations of a valid document
# --------------------------------------------------------------------------


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (dict keys and list indices) to a value inside `node`."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(_paths(v, prefix + (k,)))
    return out


def _containers(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if isinstance(node, dict) else []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.extend(_containers(v, prefix + (k,)))
    return out


def _at(node: Any, path: tuple) -> Any:
    for k in path:
        node = node[k]
    return node


def _numbers_at(doc: Any) -> list[tuple]:
    return [p for p in _paths(doc) if isinstance(_at(doc, p), (int, float)) and not isinstance(_at(doc, p), bool)]


@st.composite
def mutated(draw, docs: st.SearchStrategy, values: st.SearchStrategy, max_ops: int = 4) -> dict:
    """A document of `docs` with 0..max_ops mutations (noted in the failure report)."""
    from hypothesis import note

    doc, done = mutate(draw, draw(docs), values, max_ops)
    note(f"mutations: {done}")
    return doc


def mutate(draw, doc: dict, values: st.SearchStrategy, max_ops: int = 4) -> tuple[dict, list[str]]:
    """`doc` with 0..max_ops mutations drawn; the mutated copy and what was done (for the failure report)."""
    doc = _deep_copy(doc)
    done = []
    for _ in range(draw(st.integers(0, max_ops))):
        kind = draw(st.sampled_from(["replace", "replace", "special", "scale", "delete", "add", "duplicate"]))
        paths = _paths(doc)
        if kind == "replace" and paths:
            path = draw(st.sampled_from(paths))
            value = draw(values)
            _at(doc, path[:-1])[path[-1]] = value
            done.append(f"{'.'.join(map(str, path))} = {value!r}")
        elif kind == "special" and _numbers_at(doc):  # a number where a number belongs, of an awkward size
            path = draw(st.sampled_from(_numbers_at(doc)))
            value = draw(st.one_of(HUGE_INTS, SPECIAL_FLOATS))
            _at(doc, path[:-1])[path[-1]] = value
            done.append(f"{'.'.join(map(str, path))} = {value!r}")
        elif kind == "scale" and _numbers_at(doc):
            path = draw(st.sampled_from(_numbers_at(doc)))
            factor = draw(st.sampled_from([-1, 0, 1e-6, 0.5, 2, 10, 1e6, 1e300]))
            parent = _at(doc, path[:-1])
            try:
                parent[path[-1]] = parent[path[-1]] * factor
            except OverflowError:
                parent[path[-1]] = math.inf
            done.append(f"{'.'.join(map(str, path))} *= {factor}")
        elif kind == "delete" and paths:
            path = draw(st.sampled_from(paths))
            parent = _at(doc, path[:-1])
            del parent[path[-1]]
            done.append(f"del {'.'.join(map(str, path))}")
        elif kind == "add":
            where = draw(st.sampled_from(_containers(doc)))
            key = draw(identifiers)
            value = draw(values)
            _at(doc, where)[key] = value
            done.append(f"{'.'.join(map(str, where + (key,)))} = {value!r} (added)")
        elif kind == "duplicate":
            lists = [p for p in _paths(doc) if isinstance(_at(doc, p), list) and _at(doc, p)]
            if lists:
                path = draw(st.sampled_from(lists))
                seq = _at(doc, path)
                seq.append(_deep_copy(draw(st.sampled_from(seq))))
                done.append(f"{'.'.join(map(str, path))} += a copy of one entry")
    return doc, done


def _deep_copy(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _deep_copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_deep_copy(x) for x in v]
    return v


def byte_garbage(valid: bytes) -> st.SearchStrategy:
    """A valid file cut short, with bytes flipped or inserted, or bytes of nothing in particular."""
    n = len(valid)
    cut = st.integers(0, n).map(lambda i: valid[:i])
    flips = st.lists(st.tuples(st.integers(0, max(n - 1, 0)), st.integers(0, 255)), min_size=1, max_size=4).map(
        lambda edits: bytes(_flip(bytearray(valid), edits)))
    return st.one_of(cut, flips, st.binary(max_size=200),
                     st.sampled_from([b"", b"\xff\xfe", b"\x00" * 8, b"[[[", b"{", b"= 1", "é".encode("latin-1")]))


def _flip(data: bytearray, edits) -> bytearray:
    for i, b in edits:
        if data:
            data[i % len(data)] = b
    return data


# --------------------------------------------------------------------------
# The property
# --------------------------------------------------------------------------

# After the file: a key (`world.size_m`, `sites[2].xy`, `[controller]`, `fly_cost[1][0]`, `--set a.b=...`), or
# a message about the file as a whole (it cannot be read or parsed at all).
_SEGMENT = r'(?:[A-Za-z0-9_\-]+|"(?:[^"\\]|\\.)*")(?:\[\d+\])*'
_KEY = rf"(?:{_SEGMENT}(?:\.{_SEGMENT})*|\[[A-Za-z_]\w*\])"
WHOLE_FILE = ("not valid TOML", "not UTF-8 text", "invalid JSON at line", "top level must be", "no such",
              "cannot read")


def check_input_error(exc: BaseException, source: str | Path, *, set_option_ok: bool = False,
                      inner_file_ok: bool = False) -> str:
    """`exc` is an input error, on one line, starting with `source` (or `--set KEY=VALUE:` when the option is
    to blame; with `inner_file_ok`, `SPEC: SCENARIO:` when a campaign's scenario is) and naming a key; its
    message."""
    if not getattr(exc, "input_error", False):
        raise AssertionError(f"not an input error: {type(exc).__name__}: {exc}") from exc
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, f"message on more than one line: {msg!r}"
    source = str(source)
    if set_option_ok and msg.startswith("--set "):  # the option to blame, as typed (or quoted)
        assert re.match(r'--set (?:[^=]*=|"(?:[^"\\]|\\.)*")', msg), msg
        return msg
    assert msg.startswith(source), f"message does not start with the file {source!r}: {msg!r}"
    rest = msg[len(source):]
    if rest.startswith(" ["):  # `FILE [lidar]: key: ...`, checked by the perception config
        rest = rest[1:]
    assert rest.startswith(": ") or rest.startswith("["), f"no key after the file: {msg!r}"
    rest = rest[2:] if rest.startswith(": ") else rest
    inner = re.match(r"(?:/[^:]*?\.toml|<[^>]*>|\S+\.toml)(?: \[generate\] #\d+)?(?=: | \[)", rest)
    if inner_file_ok and inner:  # `SPEC: /path/scenario.toml: key: ...`
        return check_input_error(type(exc)(rest), inner.group(0), set_option_ok=True)
    if rest.startswith(WHOLE_FILE):
        return msg
    if set_option_ok and rest.startswith("--set "):  # `FILE: --set KEY: no site named ...`, KEY as typed
        assert re.match(r'--set (?:[^\s:]+|"(?:[^"\\]|\\.)*"): ', rest), msg
        return msg
    assert re.match(_KEY + r"(?::| =| \(| [a-z])", rest), f"no key named after the file: {msg!r}"
    return msg


def finite_everywhere(obj: Any, where: str = "") -> None:
    """Every float in a (nested) dataclass, tuple or array is finite."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            finite_everywhere(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, (tuple, list)):
        for i, x in enumerate(obj):
            finite_everywhere(x, f"{where}[{i}]")
    elif isinstance(obj, float):
        assert math.isfinite(obj), f"{where} = {obj} accepted"
    elif isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        assert np.isfinite(obj).all(), f"{where} holds non-finite values"


def files_in(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}
