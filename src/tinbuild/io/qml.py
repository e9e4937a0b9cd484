"""QGIS layer styles (``.qml`` sidecars) for the TIN and the DEM.

QGIS, when it opens a file-based layer, looks for a style file with the same folder and base
name and the extension ``.qml`` (``QgsMapLayer::styleURI``: ``<folder>/<completeBaseName>.qml``
of the data source's path, the layer name stripped) and applies it: ``dem.tif`` gets
``dem.qml``, ``tin.shp`` gets ``tin.qml``. For a GeoPackage the same ``tin.qml`` is offered to
*every* layer opened from ``tin.gpkg``; the styles written here carry
``<layerGeometryType>2</layerGeometryType>`` (polygon), so QGIS refuses the triangle style for
the ``nodes`` (points) and ``edges`` (lines) layers, which keep QGIS's default style. The
``hull`` layer is a polygon layer without ``z_mean``: with the style applied its features match
no class and are not drawn (give it a style by hand, or load the layers from the project).

Written here (QGIS 3 style format, ``<qgis version="3.28..." styleCategories=...>``):

- a DEM: ``pipe/rasterrenderer type="singlebandpseudocolor"``, an interpolated colour ramp
  (hypsometric: green, yellow, brown, white) from the DEM's minimum to its maximum data value;
- a slope raster: pseudocolour, white (flat) to dark red (steep), 0 to the data maximum;
- an aspect raster: pseudocolour on a cyclic ramp over 0..360 (north red, east yellow,
  south cyan, west blue, north red again);
- a hillshade: ``singlebandgray`` black to white, stretched 1..255;
- a triangle layer: ``renderer-v2 type="graduatedSymbol"`` on ``z_mean`` (the mean elevation of
  the three vertices, :mod:`tinbuild.attributes`), equal intervals from the minimum to the
  maximum ``z_mean`` of the written triangles (rounded outwards by about a thousandth of the
  range, so that no triangle falls outside the classes), filled with the DEM's ramp.

Every style file is written atomically (:mod:`tinbuild.io.atomic`).
"""

from __future__ import annotations

import math
import os
from xml.etree import ElementTree as ET

import numpy as np

from tinbuild.errors import InputError

__all__ = [
    "QGIS_VERSION",
    "TERRAIN_RAMP",
    "equal_interval_breaks",
    "outer_bounds",
    "qml_path",
    "raster_style",
    "vector_style",
    "write_style",
]

QGIS_VERSION = "3.28.0-Firenze"
"""The QGIS version the styles declare (3.28 LTR); later QGIS versions upgrade them on load."""

#: (position 0..1, (r, g, b)): low green, yellow, brown, high near-white.
TERRAIN_RAMP = (
    (0.0, (26, 150, 65)),
    (0.25, (166, 217, 106)),
    (0.5, (255, 255, 191)),
    (0.75, (166, 97, 26)),
    (1.0, (245, 245, 245)),
)
SLOPE_RAMP = ((0.0, (255, 255, 255)), (0.5, (253, 174, 97)), (1.0, (165, 0, 38)))
ASPECT_RAMP = (
    (0.0, (215, 25, 28)),
    (0.25, (255, 255, 51)),
    (0.5, (43, 200, 220)),
    (0.75, (44, 80, 182)),
    (1.0, (215, 25, 28)),
)
DEFAULT_CLASSES = 10


def qml_path(path) -> str:
    """The style file QGIS looks for next to ``path``: same folder and stem, ``.qml``."""
    return os.path.splitext(os.fspath(path))[0] + ".qml"


def _num(v: float) -> str:
    return repr(float(v))


def _rgb(c) -> str:
    return f"{c[0]},{c[1]},{c[2]},255"


def _hex(c) -> str:
    return "#{:02x}{:02x}{:02x}".format(*c)


def _interp(ramp, t: float):
    t = min(max(t, 0.0), 1.0)
    for (p0, c0), (p1, c1) in zip(ramp[:-1], ramp[1:], strict=True):
        if t <= p1:
            f = 0.0 if p1 == p0 else (t - p0) / (p1 - p0)
            return tuple(round(a + f * (b - a)) for a, b in zip(c0, c1, strict=True))
    return ramp[-1][1]


def _root(categories: str) -> ET.Element:
    return ET.Element(
        "qgis",
        {
            "version": QGIS_VERSION,
            "styleCategories": categories,
            "hasScaleBasedVisibilityFlag": "0",
            "minScale": "1e+08",
            "maxScale": "0",
        },
    )


def _options(parent, items: dict, tag="Option") -> None:
    opt = ET.SubElement(parent, tag, {"type": "Map"})
    for name, value in items.items():
        ET.SubElement(opt, "Option", {"name": name, "type": "QString", "value": value})


def _colorramp(parent, ramp, name="[source]") -> None:
    el = ET.SubElement(parent, "colorramp", {"type": "gradient", "name": name})
    stops = ":".join(f"{p:g};{_rgb(c)}" for p, c in ramp[1:-1])
    items = {
        "color1": _rgb(ramp[0][1]),
        "color2": _rgb(ramp[-1][1]),
        "discrete": "0",
        "rampType": "gradient",
        "stops": stops,
    }
    _options(el, items)
    for k, v in items.items():  # QGIS < 3.26 reads <prop>
        ET.SubElement(el, "prop", {"k": k, "v": v})


def _range(vmin, vmax):
    vmin, vmax = float(vmin), float(vmax)
    if not (math.isfinite(vmin) and math.isfinite(vmax)) or vmin > vmax:
        raise InputError(f"a style needs a finite range, got {vmin!r} .. {vmax!r}")
    if vmin == vmax:  # one value: a range of 1 around it
        vmin, vmax = vmin - 0.5, vmax + 0.5
    return vmin, vmax


def raster_style(vmin, vmax, kind: str = "dem") -> str:
    """The ``.qml`` text of a single-band raster; ``kind`` dem, slope, aspect or hillshade.

    ``vmin`` and ``vmax`` are the data range (ignored for aspect, 0..360, and hillshade,
    1..255; slope uses 0..``vmax``).
    """
    root = _root("Symbology|Rendering|CustomProperties")
    pipe = ET.SubElement(root, "pipe")
    if kind == "hillshade":
        rr = ET.SubElement(
            pipe,
            "rasterrenderer",
            {"type": "singlebandgray", "grayBand": "1", "gradient": "BlackToWhite",
             "opacity": "1", "alphaBand": "-1", "nodataColor": ""},
        )  # fmt: skip
        ET.SubElement(rr, "rasterTransparency")
        ce = ET.SubElement(rr, "contrastEnhancement")
        ET.SubElement(ce, "minValue").text = "1"
        ET.SubElement(ce, "maxValue").text = "255"
        ET.SubElement(ce, "algorithm").text = "StretchToMinimumMaximum"
    else:
        if kind == "dem":
            ramp = TERRAIN_RAMP
            lo, hi = _range(vmin, vmax)
        elif kind == "slope":
            ramp = SLOPE_RAMP
            lo, hi = _range(0.0, max(float(vmax), 0.0))
        elif kind == "aspect":
            ramp = ASPECT_RAMP
            lo, hi = 0.0, 360.0
        else:
            raise InputError(f"unknown raster style {kind!r}")
        rr = ET.SubElement(
            pipe,
            "rasterrenderer",
            {"type": "singlebandpseudocolor", "band": "1", "opacity": "1", "alphaBand": "-1",
             "classificationMin": _num(lo), "classificationMax": _num(hi), "nodataColor": ""},
        )  # fmt: skip
        ET.SubElement(rr, "rasterTransparency")
        mmo = ET.SubElement(rr, "minMaxOrigin")
        for tag, text in (
            ("limits", "None"),
            ("extent", "WholeRaster"),
            ("statAccuracy", "Estimated"),
            ("cumulativeCutLower", "0.02"),
            ("cumulativeCutUpper", "0.98"),
            ("stdDevFactor", "2"),
        ):
            ET.SubElement(mmo, tag).text = text
        shader = ET.SubElement(rr, "rastershader")
        crs = ET.SubElement(
            shader,
            "colorrampshader",
            {"colorRampType": "INTERPOLATED", "classificationMode": "1", "clip": "0",
             "minimumValue": _num(lo), "maximumValue": _num(hi), "labelPrecision": "2"},
        )  # fmt: skip
        _colorramp(crs, ramp)
        for p, c in ramp:
            v = lo + p * (hi - lo)
            ET.SubElement(
                crs, "item", {"alpha": "255", "value": _num(v), "label": f"{v:.6g}",
                              "color": _hex(c)},
            )  # fmt: skip
    ET.SubElement(pipe, "brightnesscontrast", {"brightness": "0", "contrast": "0", "gamma": "1"})
    ET.SubElement(
        pipe,
        "huesaturation",
        {"saturation": "0", "grayscaleMode": "0", "colorizeOn": "0", "colorizeRed": "255",
         "colorizeGreen": "128", "colorizeBlue": "128", "colorizeStrength": "100",
         "invertColors": "0"},
    )  # fmt: skip
    ET.SubElement(pipe, "rasterresampler", {"maxOversampling": "2"})
    ET.SubElement(pipe, "resamplingStage").text = "resamplingFilter"
    ET.SubElement(root, "blendMode").text = "0"
    return _serialise(root)


def equal_interval_breaks(vmin, vmax, classes: int = DEFAULT_CLASSES) -> np.ndarray:
    """``classes + 1`` class bounds from ``vmin`` to ``vmax`` (exactly those at the ends)."""
    lo, hi = _range(vmin, vmax)
    if not (isinstance(classes, int) and classes >= 1):
        raise InputError(f"the number of classes must be a positive integer, got {classes!r}")
    b = lo + (hi - lo) * np.arange(classes + 1) / classes
    b[0], b[-1] = lo, hi
    return b


def outer_bounds(vmin, vmax) -> tuple[float, float]:
    """``(lo, hi)`` with ``lo <= vmin`` and ``hi >= vmax``, rounded outwards to a step of about
    a thousandth of the range (a power of ten).

    A class bound exactly at the data minimum would miss the minimum once a format has rounded
    the attribute (a shapefile keeps 15 significant digits): the outer bounds leave room.
    """
    lo, hi = _range(vmin, vmax)
    step = 10.0 ** math.floor(math.log10((hi - lo) / 1000.0))
    digits = max(0, -int(math.floor(math.log10(step))))
    a = round(math.floor(lo / step) * step, digits)
    b = round(math.ceil(hi / step) * step, digits)
    while a > lo - step / 2:  # leave at least half a step of room
        a = round(a - step, digits)
    while b < hi + step / 2:
        b = round(b + step, digits)
    return a, b


def _fill_symbol(parent, name: str, color) -> None:
    sym = ET.SubElement(
        parent,
        "symbol",
        {"type": "fill", "name": name, "alpha": "1", "clip_to_extent": "1", "force_rhr": "0",
         "frame_rate": "10", "is_animated": "0"},
    )  # fmt: skip
    layer = ET.SubElement(
        sym, "layer", {"class": "SimpleFill", "enabled": "1", "locked": "0", "pass": "0"}
    )
    props = {
        "border_width_map_unit_scale": "3x:0,0,0,0,0,0",
        "color": _rgb(color),
        "joinstyle": "bevel",
        "offset": "0,0",
        "offset_map_unit_scale": "3x:0,0,0,0,0,0",
        "offset_unit": "MM",
        "outline_color": "35,35,35,90",
        "outline_style": "solid",
        "outline_width": "0.06",
        "outline_width_unit": "MM",
        "style": "solid",
    }
    _options(layer, props)
    for k, v in props.items():  # QGIS < 3.26 reads <prop>
        ET.SubElement(layer, "prop", {"k": k, "v": v})


def vector_style(vmin, vmax, attribute: str = "z_mean", classes: int = DEFAULT_CLASSES) -> str:
    """The ``.qml`` text of a triangle layer: a graduated fill on ``attribute``.

    ``classes`` equal intervals (:func:`equal_interval_breaks`) over the data range ``vmin`` ..
    ``vmax`` widened to :func:`outer_bounds`, each filled with the colour of its middle on
    :data:`TERRAIN_RAMP`.
    """
    breaks = equal_interval_breaks(*outer_bounds(vmin, vmax), classes)
    root = _root("Symbology|Rendering")
    rend = ET.SubElement(
        root,
        "renderer-v2",
        {"type": "graduatedSymbol", "attr": attribute, "graduatedMethod": "GraduatedColor",
         "symbollevels": "0", "forceraster": "0", "enableorderby": "0",
         "referencescale": "-1"},
    )  # fmt: skip
    ranges = ET.SubElement(rend, "ranges")
    symbols = ET.SubElement(rend, "symbols")
    n = len(breaks) - 1
    for i in range(n):
        lo, hi = breaks[i], breaks[i + 1]
        ET.SubElement(
            ranges,
            "range",
            {"lower": _num(lo), "upper": _num(hi), "symbol": str(i),
             "label": f"{lo:.6g} - {hi:.6g}", "render": "true"},
        )  # fmt: skip
        _fill_symbol(symbols, str(i), _interp(TERRAIN_RAMP, (i + 0.5) / n))
    source = ET.SubElement(rend, "source-symbol")
    _fill_symbol(source, "0", TERRAIN_RAMP[0][1])
    _colorramp(rend, TERRAIN_RAMP)
    cm = ET.SubElement(rend, "classificationMethod", {"id": "EqualInterval"})
    ET.SubElement(cm, "symmetricMode", {"enabled": "0", "symmetrypoint": "0", "astride": "0"})
    ET.SubElement(
        cm, "labelFormat", {"format": "%1 - %2", "precision": "2", "trimtrailingzeroes": "1"}
    )
    ET.SubElement(cm, "parameters")
    ET.SubElement(cm, "extraInformation")
    ET.SubElement(rend, "rotation")
    ET.SubElement(rend, "sizescale")
    ET.SubElement(root, "blendMode").text = "0"
    ET.SubElement(root, "featureBlendMode").text = "0"
    ET.SubElement(root, "layerGeometryType").text = "2"  # polygon: QGIS applies it to no other
    return _serialise(root)


def _serialise(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + body + "\n"


def write_style(path, text: str, *, overwrite: bool = False) -> str:
    """Write the style ``text`` to ``path`` atomically; returns the path."""
    from tinbuild.io.atomic import atomic_output

    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "w", encoding="utf-8") as f:
            f.write(text)
    return os.fspath(path)
