"""Issue 24: every file reader raises a PtpinError naming the file, never anything else.

Property-based (hypothesis): damaged files (truncated, bit-flipped, random bytes,
missing members, ragged arrays, wrong dtypes, bad JSON metadata) are fed to
:meth:`ptpin.SimulationResult.load`, :func:`ptpin.trajectories.from_csv` and
:func:`ptpin.load_robot` (its URDF and its SRDF). Sweep journals are read by
:mod:`ptpin.sweep` and tested there.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import ptpin  # noqa: E402
from ptpin.errors import InputFileNotFoundError  # noqa: E402
from ptpin.result import _ARRAYS  # noqa: E402
from ptpin.trajectories import from_csv  # noqa: E402

SETTINGS = settings(
    max_examples=int(os.environ.get("PTPIN_HYPOTHESIS_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
DATA = Path(__file__).parent / "data"
N, NQ, NV = 7, 3, 2  # samples, configuration and velocity sizes of the sample result


def _result() -> ptpin.SimulationResult:
    rng = np.random.default_rng(1)
    kw = {k: rng.normal(size=(N, NV)) for k in (*_ARRAYS, "joint_pos", "error")}
    kw["t"] = np.arange(N) * 1e-3
    kw["q"] = rng.normal(size=(N, NQ))
    kw["saturated"] = rng.random((N, NV)) > 0.5
    return ptpin.SimulationResult(
        **kw,
        internals={"eta": rng.normal(size=(N, NV)), "s": rng.normal(size=(N,))},
        meta={"robot": "r", "joint_names": ["a", "b"], "dt": 1e-3},
        stop_contact=np.zeros((N, NV), dtype=bool),
    )


def _members() -> dict[str, np.ndarray]:
    """The members :meth:`SimulationResult.save` writes for :func:`_result`."""
    res = _result()
    out = {k: getattr(res, k) for k in (*_ARRAYS, "joint_pos", "error")}
    out.update({f"internal__{k}": a for k, a in res.internals.items()})
    out["stop_contact"] = res.stop_contact
    out["meta_json"] = np.array(json.dumps(res.meta))
    return out


def _valid_bytes(tmp: Path) -> bytes:
    return _result().save(tmp / "valid.npz").read_bytes()


def _assert_typed(exc: BaseException, path: Path, builtin: type = ValueError) -> None:
    assert isinstance(exc, ptpin.PtpinError), f"{type(exc).__name__}: {exc}"
    assert isinstance(exc, builtin), type(exc).__mro__
    assert str(path) in str(exc), str(exc)


def _damage(data: bytes, draw: st.DrawFn) -> bytes:
    how = draw(st.sampled_from(["truncate", "flip", "random", "zip-like"]))
    if how == "truncate":
        return data[: draw(st.integers(0, len(data) - 1))]
    if how == "flip":
        out = bytearray(data)
        for _ in range(draw(st.integers(1, 16))):
            i = draw(st.integers(0, len(out) - 1))
            out[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(out)
    if how == "random":
        return draw(st.binary(max_size=3000))
    return b"PK\x03\x04" + draw(st.binary(max_size=3000))  # a zip's magic, then junk


# ---- SimulationResult.load: damaged bytes -------------------------------------------
@SETTINGS
@given(data=st.data())
def test_damaged_result_bytes_load_or_raise_a_configuration_error_naming_the_file(tmp_path, data):
    valid = _valid_bytes(tmp_path)
    path = tmp_path / "damaged.npz"
    damaged = _damage(valid, data.draw)
    path.write_bytes(damaged)
    try:
        res = ptpin.SimulationResult.load(path)
    except Exception as exc:  # the property: only typed errors
        _assert_typed(exc, path)
        return
    # a flip that no checksum covers (a timestamp, a name's case...): still a whole result
    assert len(res) == N and res.v.shape == (N, NV) and res.q.shape == (N, NQ)
    assert res.saturated.dtype == bool and isinstance(res.meta, dict)


def test_a_truncated_result_is_refused_at_every_length(tmp_path):
    valid = _valid_bytes(tmp_path)
    path = tmp_path / "cut.npz"
    for k in sorted({0, 1, 10, 100, len(valid) // 2, len(valid) - 22, len(valid) - 1}):
        path.write_bytes(valid[:k])
        with pytest.raises(ptpin.ConfigurationError, match=r"cannot be read as a result") as info:
            ptpin.SimulationResult.load(path)
        _assert_typed(info.value, path)


def test_a_missing_result_file_is_an_input_file_not_found_error(tmp_path):
    with pytest.raises(InputFileNotFoundError, match=r"result file .*none\.npz") as info:
        ptpin.SimulationResult.load(tmp_path / "none.npz")
    _assert_typed(info.value, tmp_path / "none.npz", FileNotFoundError)
    with pytest.raises(InputFileNotFoundError, match=r"not a file"):
        ptpin.SimulationResult.load(tmp_path)  # a folder


# ---- SimulationResult.load: archives whose members are wrong -------------------------
REQUIRED = [*_ARRAYS, "joint_pos", "error", "meta_json"]


@st.composite
def bad_members(draw: st.DrawFn) -> tuple[dict[str, np.ndarray], str]:
    """The members of a valid result with one thing wrong, and a regex of the message."""
    m = _members()
    how = draw(
        st.sampled_from(["missing", "ragged", "columns", "dtype", "ndim", "meta", "internal"])
    )
    name = draw(st.sampled_from(REQUIRED[:-1]))
    if how == "missing":
        name = draw(st.sampled_from(REQUIRED))
        del m[name]
        return m, rf"no member '{name}'"
    if how == "ragged":  # one member shorter or longer than the others
        k = draw(st.sampled_from([-N, -3, -1, 1, 4]))
        a = m[name]
        m[name] = a[: N + k] if k < 0 else np.concatenate([a, a[:k]])
        return m, rf"member '(t|v|q|{name})' has shape"
    if how == "columns" and name not in ("t", "q"):
        m[name] = np.concatenate([m[name], m[name][:, :1]], axis=1)
        return m, rf"member '\w+' has shape \({N}, [{NV}{NV + 1}]\)"  # v's nv or theirs
    if how == "internal":
        m["internal__eta"] = m["internal__eta"][:-2]
        return m, r"member 'internal__eta' has shape \(5, 2\)"
    if how == "dtype" or how == "columns":
        bad = draw(st.sampled_from(["str", "complex", "object", "bool-or-float"]))
        a = m[name]
        if bad == "str":
            m[name] = a.astype(str)
        elif bad == "complex":
            m[name] = a.astype(complex)
        elif bad == "object":
            m[name] = a.astype(object)  # written pickled; read with allow_pickle=False
            return m, rf"{name}: .*pickle"
        else:  # saturated as numbers, numbers as booleans
            m[name] = a.astype(float) if name == "saturated" else a > 0
        return m, rf"member '{name}' has shape .* dtype"
    if how == "ndim":
        m[name] = np.float64(1.0) if draw(st.booleans()) else m[name][..., None, None]
        return m, rf"member '(t|v|q|{name})' has shape"
    meta = draw(
        st.one_of(
            st.text(max_size=40).filter(lambda s: not _is_json_object(s)),
            st.sampled_from(["[1, 2]", "3", '"x"', "null", "{", "{'a': 1}"]),
        )
    )
    m["meta_json"] = np.array(meta)
    return m, r"meta_json"


def _is_json_object(text: str) -> bool:
    try:
        return isinstance(json.loads(text), dict)
    except ValueError:
        return False


@SETTINGS
@given(case=bad_members(), compressed=st.booleans())
def test_result_archives_with_a_bad_member_are_refused_naming_file_and_member(
    tmp_path, case, compressed
):
    members, match = case
    path = tmp_path / "bad.npz"
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **members)
    path.write_bytes(buf.getvalue())
    with pytest.raises(ptpin.ConfigurationError, match=match) as info:
        ptpin.SimulationResult.load(path)
    _assert_typed(info.value, path)


def test_a_ragged_result_no_longer_loads_silently(tmp_path):
    m = _members()
    m["tau"] = m["tau"][:-1]
    path = tmp_path / "ragged.npz"
    np.savez(path, **m)
    with pytest.raises(ptpin.ConfigurationError, match=r"'tau' has shape \(6, 2\).*N = 7"):
        ptpin.SimulationResult.load(path)


def test_a_saved_result_still_round_trips(tmp_path):
    res = _result()
    back = ptpin.SimulationResult.load(res.save(tmp_path / "r.npz"))
    for k in (*_ARRAYS, "joint_pos", "error", "stop_contact"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    assert back.meta == res.meta and set(back.internals) == {"eta", "s"}
    empty = res.truncated(0)
    assert len(ptpin.SimulationResult.load(empty.save(tmp_path / "e.npz"))) == 0


def test_a_single_npy_array_is_not_a_result(tmp_path):
    path = tmp_path / "one.npz"
    with path.open("wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(ptpin.ConfigurationError, match=r"one array, not an npz archive"):
        ptpin.SimulationResult.load(path)


# ---- trajectory CSV -----------------------------------------------------------------
CSV = b"t,j0,j1\n0,0.0,0.1\n0.5,0.2,0.3\n1.0,0.4,0.5\n"


@SETTINGS
@given(data=st.data())
def test_damaged_csv_files_give_a_spline_or_a_configuration_error_naming_the_file(tmp_path, data):
    path = tmp_path / "ref.csv"
    path.write_bytes(_damage(CSV, data.draw))
    try:
        sp = from_csv(path, joint_names=("j0", "j1"))
    except Exception as exc:
        _assert_typed(exc, path)
        return
    assert np.all(np.isfinite(sp(float(sp.times[-1])).q))


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"t,j0\n0,\xff\xfe\n1,2\n", r"cannot be read as UTF-8 CSV text"),
        (b"t,j0,j1\n1,0,0\n0,1,1\n", r"ref\.csv'.*times must increase strictly"),
        (b"\xef\xbb\xbft,j0,j1\n0,0,0\n1,1,1\n", None),  # a BOM (Excel) is fine
    ],
)
def test_csv_bytes_and_times(tmp_path, content, match):
    path = tmp_path / "ref.csv"
    path.write_bytes(content)
    if match is None:
        assert from_csv(path, joint_names=("j0", "j1")).names == ["j0", "j1"]
        return
    with pytest.raises(ptpin.ConfigurationError, match=match) as info:
        from_csv(path, joint_names=("j0", "j1"))
    _assert_typed(info.value, path)


# ---- URDF and SRDF ------------------------------------------------------------------
URDF = (DATA / "cartpole_bullet.urdf").read_bytes()
SRDF = b"""<?xml version="1.0"?>
<robot name="physics"><group name="all"><joint name="slider_to_cart"/></group>
<group_state name="home" group="all"><joint name="slider_to_cart" value="0.5"/></group_state>
</robot>
"""


@SETTINGS
@given(data=st.data())
def test_damaged_urdf_files_load_or_raise_a_urdf_error_naming_the_file(tmp_path, data):
    path = tmp_path / "r.urdf"
    path.write_bytes(_damage(URDF, data.draw))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ptpin.URDFWarning)
            robot = ptpin.load_robot(path)
    except Exception as exc:
        _assert_typed(exc, path)
        return
    assert robot.nv >= 1


@SETTINGS
@given(data=st.data())
def test_damaged_srdf_files_load_or_raise_a_urdf_error_naming_the_file(tmp_path, data):
    urdf = tmp_path / "r.urdf"
    urdf.write_bytes(URDF)
    path = tmp_path / "r.srdf"
    path.write_bytes(_damage(SRDF, data.draw))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ptpin.URDFWarning)
            ptpin.load_robot(urdf, srdf=path)
    except Exception as exc:
        _assert_typed(exc, path)


def test_a_mimic_tag_with_a_non_numeric_multiplier_names_the_joint(tmp_path):
    text = URDF.decode().replace(
        '<joint name="cart_to_pole" type="continuous">',
        '<joint name="cart_to_pole" type="continuous"><mimic joint="slider_to_cart" '
        'multiplier="abc"/>',
    )
    path = tmp_path / "m.urdf"
    path.write_text(text)
    with pytest.raises(ptpin.URDFError, match=r"mimic joint 'cart_to_pole' of .*m\.urdf") as info:
        ptpin.load_robot(path)
    _assert_typed(info.value, path)


# ---- sweep TOML -------------------------------------------------------------------
TOML = b'robot = "planar_2dof"\nduration = 0.5\n\n[grid]\npayload = [0.0, 0.5]\n'


@SETTINGS
@given(data=st.data())
def test_damaged_sweep_configs_load_or_raise_a_configuration_error_naming_the_file(tmp_path, data):
    from ptpin.sweep import read_config

    path = tmp_path / "sweep.toml"
    path.write_bytes(_damage(TOML, data.draw))
    try:
        read_config(path)
    except Exception as exc:
        _assert_typed(exc, path)


def test_a_sweep_config_that_is_not_utf8_names_the_file_and_the_byte(tmp_path):
    from ptpin.errors import ConfigurationError
    from ptpin.sweep import read_config

    path = tmp_path / "sweep.toml"
    path.write_bytes(b'robot = "planar_2dof"\n# \xff\xfe\n')
    with pytest.raises(ConfigurationError, match=r"sweep.toml' is not UTF-8 text \(byte 24\)"):
        read_config(path)


def test_a_sweep_config_with_an_unknown_knob_names_the_file(tmp_path):
    """Found by the hypothesis test above (a flipped byte: 'payload' -> 'qayload'): the
    grid's own error named the knob but not the file it came from."""
    from ptpin.sweep import read_config

    path = tmp_path / "sweep.toml"
    path.write_text("[grid]\nqayload = [0.1]\n")
    with pytest.raises(
        ptpin.ConfigurationError, match=r"sweep\.toml.*unknown sweep knob 'qayload'"
    ):
        read_config(path)
