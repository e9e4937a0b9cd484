"""The vectorised shapefile writer's number formatting and field widths."""

import numpy as np
import pytest

from tinbuild.errors import OutputError
from tinbuild.io.write import shapefile
from tinbuild.io.write.shapefile import _DIGIT_PAIRS, _format_integers, _format_reals, dbf_fields


def _format(values, decimals, width):
    values = np.asarray(values, dtype=np.float64)
    out = np.full((len(values), width + 2), 32, dtype=np.uint8)
    bad = _format_reals(values, 10.0**decimals, decimals, width, out, 1, _DIGIT_PAIRS)
    return bad, [bytes(r).decode("ascii") for r in out]


@pytest.mark.parametrize("decimals", [0, 1, 2, 3, 6, 9, 13, 14, 15])
def test_reals_match_printf(decimals):
    """Byte for byte what C's printf("%W.Df") gives (Python's % is correctly rounded too)."""
    rng = np.random.default_rng(decimals)
    width = 40
    values = np.concatenate(
        [
            rng.normal(0, 1, 3000) * 10.0 ** rng.integers(-10, 16 - decimals, 3000),
            # exact binary fractions: many sit exactly half-way between two decimals (ties)
            (2 * rng.integers(-(10**6), 10**6, 3000) + 1) / 2.0 ** rng.integers(1, 20, 3000),
            [0.0, -0.0, 0.5, 1.5, 2.5, -2.5, 0.125, 0.375, 1 / 128, 5e-16, -1e-20, 9.5, 99.5],
        ]
    )
    values = values[np.abs(values) * 10.0**decimals < 2.0**52]
    bad, got = _format(values, decimals, width)
    assert bad == -1
    for text, v in zip(got, values, strict=True):
        # printf semantics on purpose: %-formatting is C printf's
        assert text == " " + "%*.*f" % (width, decimals, v) + " ", repr(v)  # noqa: UP031


def test_reals_nan_inf_and_overflow():
    bad, got = _format([np.nan, np.inf, -np.inf, -0.0], 2, 6)
    assert bad == -1
    assert got == [" ****** ", "    inf ", "   -inf ", "  -0.00 "]
    bad, _ = _format([1.0, 12345.678], 2, 6)
    assert bad == 1  # "12345.68" needs 8 characters


def test_integers():
    values = np.array([0, 7, -1, 123456789, -12345678], dtype=np.int64)
    out = np.full((len(values), 9), 32, dtype=np.uint8)
    assert _format_integers(values, 9, out, 0) == -1
    assert [bytes(r).decode() for r in out] == ["%9d" % v for v in values]  # noqa: UP031
    out = np.full((1, 3), 32, dtype=np.uint8)
    assert _format_integers(np.array([-100], dtype=np.int64), 3, out, 0) == 0


def test_field_widths_follow_the_data():
    cols = {
        "id": np.array([0, 5], dtype=np.int32),
        "nbr1": np.array([-1, 2], dtype=np.int32),
        "z": np.array([123.25, -7.0]),
        "slope": np.array([1.0, np.inf]),
        "big": np.array([9.999999999999998, 1.0]),  # rounds up to 10 at 14 decimals
    }
    f = {x.name: x for x in dbf_fields(cols)}
    assert (f["id"].width, f["id"].decimals, f["id"].is_integer) == (9, 0, True)
    assert (f["z"].width, f["z"].decimals) == (1 + 3 + 1 + 12, 12)  # sign, 3 digits, ., 12
    assert f["slope"].width >= 4
    assert f["big"].decimals == 13  # two integer digits after rounding
    with pytest.raises(OutputError, match="longer than the 10 characters"):
        dbf_fields({"much_too_long": np.zeros(2)})
    with pytest.raises(OutputError, match="too large"):
        dbf_fields({"huge": np.array([1e300])})


def test_written_dbf_round_trip(tmp_path):
    """Every value comes back as the correctly rounded decimal (15 significant digits)."""
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 1, (10, 3))
    tri = np.array([[0, 1, 2], [3, 4, 5]], dtype=np.int32)
    cols = {"id": np.array([0, 1], dtype=np.int32), "v": np.array([1 / 3, -2 / 3])}
    paths = {e: tmp_path / f"t{e}" for e in (".shp", ".shx", ".dbf", ".prj", ".cpg")}
    shapefile.write_triangle_shapefile(paths, pts, tri, cols)
    raw = paths[".dbf"].read_bytes()
    assert raw[0] == 3 and raw[-1] == 0x1A
    assert int.from_bytes(raw[4:8], "little") == 2
    assert b"0.33333333333333" in raw and b"-0.66666666666667" in raw
