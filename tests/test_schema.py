"""The kernel's one schema: Python packing and the generated C++ views agree."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from ptpin._fast.schema import Codes, Field, Layout, render_header
from ptpin.errors import ConfigurationError

LAYOUT = Layout("demo", (Field("T"), Field("kp", True), Field("m"), Field("kd", True)))


def test_pack_orders_scalars_then_arrays_and_round_trips():
    block = LAYOUT.pack(3, {"T": 1.5, "kp": [1, 2, 3], "m": 2.0, "kd": 7.0})
    np.testing.assert_array_equal(block, [1.5, 2.0, 1, 2, 3, 7, 7, 7])
    assert LAYOUT.size(3) == 8 and LAYOUT.offset("kd", 3) == 5
    back = LAYOUT.unpack(block, 3)
    assert back["T"] == 1.5 and list(back["kd"]) == [7, 7, 7]


def test_unpack_batch_is_unpack_row_by_row():
    rows = [{"T": b, "kp": [b, 2 * b, 3 * b], "m": -b, "kd": 0.5 * b} for b in (1.0, 2.0, 4.0)]
    blocks = LAYOUT.pack_batch(3, rows)
    cols = LAYOUT.unpack_batch(blocks, 3)
    for b, block in enumerate(blocks):
        one = LAYOUT.unpack(block, 3)
        for name in LAYOUT.names:
            np.testing.assert_array_equal(cols[name][b], one[name])
    assert cols["T"].shape == (3,) and cols["kd"].shape == (3, 3)
    np.testing.assert_array_equal(blocks, np.stack([LAYOUT.pack(3, r) for r in rows]))
    mixed = [dict(rows[0], kp=1.0), rows[1]]  # a scalar for one item, an array for the other
    np.testing.assert_array_equal(
        LAYOUT.pack_batch(3, mixed), np.stack([LAYOUT.pack(3, r) for r in mixed])
    )
    with pytest.raises(ConfigurationError, match=r"\['m'\] are NaN"):
        LAYOUT.pack_batch(3, [rows[0], dict(rows[1], m=float("nan"))])
    with pytest.raises(ConfigurationError, match=r"blocks must have shape \(B, 8\), got \(8,\)"):
        LAYOUT.unpack_batch(blocks[0], 3)


def test_pack_refuses_missing_unknown_and_misshaped_fields():
    with pytest.raises(
        ConfigurationError, match=r"missing fields \['kd'\].*unknown fields \['x'\]"
    ):
        LAYOUT.pack(3, {"T": 1, "kp": 1, "m": 1, "x": 0})
    with pytest.raises(ConfigurationError, match="'kp' must be \\(3,\\) or a scalar"):
        LAYOUT.pack(3, {"T": 1, "kp": [1, 2], "m": 1, "kd": 1})
    with pytest.raises(ConfigurationError, match=r"\['m'\] are NaN"):
        LAYOUT.pack(3, {"T": 1, "kp": 1, "m": float("nan"), "kd": 1})
    with pytest.raises(ConfigurationError, match="repeated"):
        Layout("x", (Field("a"), Field("a", True)))


@pytest.mark.skipif(shutil.which("g++") is None, reason="needs g++")
def test_generated_header_reads_what_pack_wrote(tmp_path):
    (tmp_path / "ptpin_layout.hpp").write_text(render_header([LAYOUT]))
    src = tmp_path / "main.cpp"
    src.write_text(
        '#include "ptpin_layout.hpp"\n#include <cstdio>\n'
        "int main() { double p[8] = {1.5, 2.0, 1, 2, 3, 7, 8, 9};\n"
        "  ptpin::layout::demo::View v{p, 3};\n"
        '  std::printf("%g %g %g %g %d", v.T(), v.m(), v.kp(2), v.kd(1), ptpin::layout::demo::size(3));\n'
        "  return 0; }\n"
    )
    exe = tmp_path / "main"
    subprocess.run(["g++", "-std=c++17", str(src), "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    assert out == "1.5 2 3 8 8"


def _enums(header: str) -> dict[str, dict[str, int]]:
    """The generated header's enums: name -> {constant: value}."""
    out = {}
    for name, body in re.findall(r"enum (\w+) : int \{([^}]*)\};", header):
        pairs = (item.split("=") for item in body.split(","))
        out[name] = {k.strip(): int(v) for k, v in pairs}
    return out


def test_every_dispatch_code_is_in_the_generated_header_with_its_value():
    from ptpin._fast import controller_layouts as cl
    from ptpin._fast import plant_layouts as pl
    from ptpin._fast.compiler import _generated_header
    from ptpin.controllers.joint_space import ACTUATIONS, LIMITS

    enums = _enums(_generated_header())
    expected = {
        "Kind": {f"K_{k.upper().replace('-', '_')}": i for i, k in enumerate(cl.KINDS)}
        | {"K_COUNT": len(cl.KINDS)},
        "Compensation": {"C_NONE": 0, "C_GRAVITY": 1, "C_FULL": 2},
        "ObserverKind": {f"O_{k.upper()}": v for k, v in cl._OBSERVER_KINDS.items()},
        "Law": {f"LAW_{k.upper().replace('-', '_')}": v for k, v in cl._CODES["law"].items()},
        "Variant": {f"V_{k.upper()}": v for k, v in cl._CODES["variant"].items()},
        "ObserverInit": {f"INIT_{k.upper()}": v for k, v in cl._CODES["observer_init"].items()},
        "Saturation": {
            f"SAT_{k.upper().replace('-', '_')}": v for k, v in cl._CODES["saturation"].items()
        },
        "JointSpaceLaw": {f"JL_{k.upper().replace('-', '_')}": v for k, v in cl._JS_LAWS.items()},
        "Actuation": {f"ACT_{k.upper().replace('-', '_')}": i for i, k in enumerate(ACTUATIONS)},
        "JointSpaceObserver": {f"JO_{k.upper()}": v for k, v in cl._JS_OBSERVERS.items()},
        "Limit": {f"LIM_{k.upper().replace('-', '_')}": i for i, k in enumerate(LIMITS)},
        "PtcInternal": {f"I_{k.upper()}": i for i, k in enumerate(cl.INTERNALS["ptc"])}
        | {"I_COUNT": len(cl.INTERNALS["ptc"])},
        "MeasureKind": {f"MEASURE_{k.upper()}": i for i, k in enumerate(pl.MEASURE_KINDS)},
    }
    assert enums == expected
    # every string-valued choice the ptc block carries has its enum
    assert {c.name for c in cl.CODES} >= {
        "Compensation",
        "ObserverInit",
        "Variant",
        "Saturation",
        "Law",
    }
    assert len(cl._CODES) == 5


def test_the_cpp_sources_name_the_generated_codes_instead_of_numbers():
    from ptpin._fast import controller_layouts as cl
    from ptpin._fast import plant_layouts as pl
    from ptpin._fast.compiler import _SOURCE

    sources = {p.name: p.read_text() for p in _SOURCE.parent.glob("*.[ch]pp")}
    consts = [codes.constant(k) for codes in cl.CODES + pl.CODES for k, _ in codes.values]
    coded = "variant|law|observer_init|saturation|compensation|obs_kind|actuation|limit|observer"
    bare = [
        rf"P\.({coded})\(\)\)?\s*(==|!=|>=|<=|>|<)\s*\d",  # a code field against a number
        r"\b(comp|obs|kind|s\.kind)\s*(==|!=)\s*\d",  # a decoded code against a number
        r"\bcase\s+\d+\s*:",  # a switch on a bare number
    ]
    for name, text in sources.items():
        for pattern in bare:
            assert re.search(pattern, text) is None, (name, re.search(pattern, text))
        for const in consts:  # no hand-written copy of a generated enum
            assert re.search(rf"enum[^;{{]*\{{[^}}]*\b{const}\b", text) is None, (name, const)
    text = sources["controllers.cpp"] + sources["kernel.cpp"]
    for const in ("K_PTC", "C_FULL", "O_ESO", "LAW_PD_OBSERVER", "V_BLEND", "INIT_MEASURED",
                  "SAT_CLIP", "JL_PD_OBSERVER", "JO_ESO", "ACT_INERTIA", "LIM_SCALE_CLOSEST",
                  "I_RHO", "MEASURE_DELAY"):  # fmt: skip
        assert const in text


def test_codes_refuse_repeated_values_and_render_a_count():
    with pytest.raises(ConfigurationError, match="repeat a name or a value"):
        Codes.of("X", "X_", {"a": 0, "b": 0})
    assert Codes.of("X", "X_", ("a-b", "c"), count=True).header() == (
        "enum X : int { X_A_B = 0, X_C = 1, X_COUNT = 2 };"
    )
