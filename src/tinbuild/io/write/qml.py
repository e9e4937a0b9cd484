"""QGIS layer styles: ``.qml`` sidecars for the TIN and the DEM, and the styles of a
GeoPackage's layers.

QGIS, when it opens a file-based layer, looks for a style file with the same folder and base
name and the extension ``.qml`` (``QgsMapLayer::styleURI``: ``<folder>/<completeBaseName>.qml``
of the data source's path, the layer name stripped) and applies it: ``dem.tif`` gets
``dem.qml``, ``tin.shp`` gets ``tin.qml``. For a GeoPackage that one file would be offered to
*every* layer of ``tin.gpkg``; so a GeoPackage gets no sidecar but one style per layer in its
``layer_styles`` table (:func:`tinbuild.io.write.vector_out.write_tin`'s ``styles``), which QGIS
reads first. Each vector style carries its ``<layerGeometryType>`` (0 points, 1 lines,
2 polygons): QGIS refuses a style made for another geometry type.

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
  range, so that no triangle falls outside the classes), filled with the DEM's ramp;
- the edges layer (:func:`edge_style`): ``categorizedSymbol`` on ``constraint``, breaklines
  drawn apart from (and above) ordinary edges;
- the hull (:func:`hull_style`): an outline without fill; the nodes (:func:`node_style`):
  small points;
- contour lines (:func:`contour_style`): ``RuleRenderer``, every fifth level thicker and
  labelled with its ``elev`` (rule-based labels), the others thin.

Every style file is written atomically (:mod:`tinbuild.io.write.atomic`).
"""

from __future__ import annotations

import math
import os
from xml.etree import ElementTree as ET

import numpy as np

from tinbuild.errors import InputError

__all__ = [
    "EDGE_CLASSES",
    "QGIS_VERSION",
    "TERRAIN_RAMP",
    "contour_style",
    "edge_style",
    "equal_interval_breaks",
    "hull_style",
    "index_contour_filter",
    "node_style",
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
#: dz (``--also dz``): fill (below the base) blue, 0 white, cut (above) red; symmetric about 0.
DZ_RAMP = ((0.0, (33, 102, 172)), (0.5, (247, 247, 247)), (1.0, (178, 24, 43)))
ASPECT_RAMP = (
    (0.0, (215, 25, 28)),
    (0.25, (255, 255, 51)),
    (0.5, (43, 200, 220)),
    (0.75, (44, 80, 182)),
    (1.0, (215, 25, 28)),
)
DEFAULT_CLASSES = 10
POINT, LINE, POLYGON = 0, 1, 2
"""QGIS's geometry types (``<layerGeometryType>`` of a vector style)."""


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
    """The ``.qml`` text of a single-band raster; ``kind`` dem, slope, aspect, hillshade or dz.

    ``vmin`` and ``vmax`` are the data range (ignored for aspect, 0..360, and hillshade,
    1..255; slope uses 0..``vmax``, dz -m..m with m the larger of their sizes).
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
        elif kind == "dz":
            ramp = DZ_RAMP
            m = max(abs(float(vmin)), abs(float(vmax))) or 1.0
            lo, hi = -m, m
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


_NO_SCALE = "3x:0,0,0,0,0,0"


def _symbol(parent, kind: str, name: str, layer_class: str, props: dict, level: int = 0) -> None:
    """A one-layer QGIS symbol (``kind`` fill, line or marker) with its properties written both
    as an ``Option`` map (QGIS >= 3.26) and as ``prop`` elements (older QGIS); ``level`` is the
    layer's drawing pass (used when the renderer draws with symbol levels)."""
    sym = ET.SubElement(
        parent,
        "symbol",
        {"type": kind, "name": name, "alpha": "1", "clip_to_extent": "1", "force_rhr": "0",
         "frame_rate": "10", "is_animated": "0"},
    )  # fmt: skip
    layer = ET.SubElement(
        sym, "layer", {"class": layer_class, "enabled": "1", "locked": "0", "pass": str(level)}
    )
    _options(layer, props)
    for k, v in props.items():  # QGIS < 3.26 reads <prop>
        ET.SubElement(layer, "prop", {"k": k, "v": v})


def _fill_props(color, outline=(35, 35, 35, 90), width: float = 0.06, fill: bool = True) -> dict:
    return {
        "border_width_map_unit_scale": _NO_SCALE,
        "color": _rgb(color),
        "joinstyle": "bevel",
        "offset": "0,0",
        "offset_map_unit_scale": _NO_SCALE,
        "offset_unit": "MM",
        "outline_color": ",".join(str(v) for v in outline),
        "outline_style": "solid",
        "outline_width": f"{width:g}",
        "outline_width_unit": "MM",
        "style": "solid" if fill else "no",
    }


def _line_props(color, width: float, style: str = "solid") -> dict:
    return {
        "capstyle": "round",
        "joinstyle": "round",
        "line_color": _rgb(color),
        "line_style": style,
        "line_width": f"{width:g}",
        "line_width_unit": "MM",
        "offset": "0",
        "offset_map_unit_scale": _NO_SCALE,
        "offset_unit": "MM",
        "width_map_unit_scale": _NO_SCALE,
    }


def _fill_symbol(parent, name: str, color) -> None:
    _symbol(parent, "fill", name, "SimpleFill", _fill_props(color))


def vector_style(vmin, vmax, attribute: str = "z_mean", classes: int = DEFAULT_CLASSES) -> str:
    """The ``.qml`` text of a triangle layer: a graduated fill on ``attribute``.

    ``classes`` equal intervals (:func:`equal_interval_breaks`) over the data range ``vmin`` ..
    ``vmax`` widened to :func:`outer_bounds`, each filled with the colour of its middle on
    :data:`TERRAIN_RAMP`.
    """
    breaks = equal_interval_breaks(*outer_bounds(vmin, vmax), classes)
    root = _root("Symbology|Rendering")
    rend = _renderer(root, "graduatedSymbol", attr=attribute, graduatedMethod="GraduatedColor")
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
    return _vector_tail(root, rend, POLYGON)  # polygon: QGIS applies it to no other


def _vector_tail(root, rend, geometry: int) -> str:
    """The end of a vector style: blend modes and the geometry type it is made for (QGIS
    refuses a style of another geometry type)."""
    ET.SubElement(rend, "rotation")
    ET.SubElement(rend, "sizescale")
    ET.SubElement(root, "blendMode").text = "0"
    ET.SubElement(root, "featureBlendMode").text = "0"
    ET.SubElement(root, "layerGeometryType").text = str(geometry)
    return _serialise(root)


def _renderer(root, kind: str, levels: bool = False, **attributes) -> ET.Element:
    """The ``renderer-v2`` element; ``levels``: draw with symbol levels (by layer pass)."""
    base = {"symbollevels": "1" if levels else "0", "forceraster": "0", "enableorderby": "0",
            "referencescale": "-1"}  # fmt: skip
    return ET.SubElement(root, "renderer-v2", {"type": kind, **attributes, **base})


#: (constraint value, label, colour, width in mm, line style): the edges layer's classes,
#: drawn in this order (breaklines above ordinary edges).
EDGE_CLASSES = (
    ("none", "edge", (150, 150, 150), 0.1, "solid"),
    ("soft", "soft breakline", (31, 120, 180), 0.5, "dash"),
    ("hard", "hard breakline", (227, 26, 28), 0.7, "solid"),
)


def edge_style(attribute: str = "constraint") -> str:
    """The style of the edges layer: categorised on ``attribute`` (``none`` / ``soft`` /
    ``hard``, :data:`EDGE_CLASSES`): thin grey edges, dashed blue soft and thick red hard
    breaklines, drawn with symbol levels so that breaklines lie above the other edges."""
    root = _root("Symbology|Rendering")
    rend = _renderer(root, "categorizedSymbol", levels=True, attr=attribute)
    categories = ET.SubElement(rend, "categories")
    symbols = ET.SubElement(rend, "symbols")
    for i, (value, label, color, width, style) in enumerate(EDGE_CLASSES):
        ET.SubElement(
            categories,
            "category",
            {"value": value, "symbol": str(i), "label": label, "render": "true"},
        )
        _symbol(symbols, "line", str(i), "SimpleLine", _line_props(color, width, style), i)
    source = ET.SubElement(rend, "source-symbol")
    _symbol(source, "line", "0", "SimpleLine", _line_props(EDGE_CLASSES[0][2], 0.1))
    return _vector_tail(root, rend, LINE)


def _single(kind: str, layer_class: str, props: dict, geometry: int) -> str:
    root = _root("Symbology|Rendering")
    rend = _renderer(root, "singleSymbol")
    symbols = ET.SubElement(rend, "symbols")
    _symbol(symbols, kind, "0", layer_class, props)
    return _vector_tail(root, rend, geometry)


def hull_style() -> str:
    """The style of the hull layer: its outline only (no fill), dark grey, 0.6 mm."""
    return _single(
        "fill", "SimpleFill", _fill_props((0, 0, 0), (50, 50, 50, 255), 0.6, fill=False), POLYGON
    )


def node_style() -> str:
    """The style of the nodes layer: small dark points (1 mm circles)."""
    props = {
        "angle": "0",
        "color": "40,40,40,255",
        "name": "circle",
        "offset": "0,0",
        "offset_map_unit_scale": _NO_SCALE,
        "offset_unit": "MM",
        "outline_color": "255,255,255,255",
        "outline_style": "solid",
        "outline_width": "0.1",
        "outline_width_unit": "MM",
        "scale_method": "diameter",
        "size": "1",
        "size_map_unit_scale": _NO_SCALE,
        "size_unit": "MM",
    }
    return _single("marker", "SimpleMarker", props, POINT)


def index_contour_filter(interval: float, base: float = 0.0, every: int = 5, attribute="elev"):
    """The QGIS expression true on every ``every``-th level ``base + k * interval`` (k a
    multiple of ``every``: with base 0 and interval 10, the levels 0, 50, 100, ...)."""
    if not (math.isfinite(interval) and interval > 0 and math.isfinite(base)):
        raise InputError(f"contour styles need a positive interval, got {interval!r}")
    k = f'(("{attribute}" - {_num(base)}) / {_num(interval)})'
    return f"abs({k} - {every} * round({k} / {every})) < 0.001"


def contour_style(interval: float, base: float = 0.0, every: int = 5) -> str:
    """The style of contour lines: a rule-based renderer, every ``every``-th level
    (:func:`index_contour_filter`) thick and labelled with its ``elev``, the others thin."""
    index = index_contour_filter(interval, base, every)
    root = _root("Symbology|Labeling|Rendering")
    root.set("labelsEnabled", "1")
    rend = _renderer(root, "RuleRenderer")
    rules = ET.SubElement(rend, "rules", {"key": "{tinbuild-contours}"})
    symbols = ET.SubElement(rend, "symbols")
    brown = (130, 80, 30)
    for i, (label, rule, width) in enumerate(
        ((f"index (every {every}th level)", index, 0.6), ("intermediate", "ELSE", 0.2))
    ):
        ET.SubElement(
            rules,
            "rule",
            {"key": f"{{tinbuild-contours-{i}}}", "filter": rule, "symbol": str(i),
             "label": label},
        )  # fmt: skip
        _symbol(symbols, "line", str(i), "SimpleLine", _line_props(brown, width))
    _contour_labels(root, index, brown)
    return _vector_tail(root, rend, LINE)


def _contour_labels(root, rule: str, color) -> None:
    """Rule-based labels: ``elev`` along the index contours, on the line, with a halo."""
    labeling = ET.SubElement(root, "labeling", {"type": "rule-based"})
    rules = ET.SubElement(labeling, "rules", {"key": "{tinbuild-labels}"})
    r = ET.SubElement(
        rules, "rule", {"key": "{tinbuild-labels-0}", "filter": rule, "description": "index"}
    )
    settings = ET.SubElement(r, "settings", {"calloutType": "simple"})
    style = ET.SubElement(
        settings,
        "text-style",
        {"fieldName": "elev", "isExpression": "0", "fontSize": "8", "fontSizeUnit": "Point",
         "textColor": _rgb(color), "textOpacity": "1", "namedStyle": "Regular",
         "fontWeight": "50", "fontItalic": "0", "multilineHeight": "1"},
    )  # fmt: skip
    ET.SubElement(
        style,
        "text-buffer",
        {"bufferDraw": "1", "bufferSize": "0.8", "bufferSizeUnits": "MM",
         "bufferColor": "255,255,255,255", "bufferOpacity": "1", "bufferNoFill": "1",
         "bufferJoinStyle": "128"},
    )  # fmt: skip
    ET.SubElement(
        settings,
        "text-format",
        {"formatNumbers": "0", "decimals": "3", "plussign": "0", "wrapChar": "",
         "multilineAlign": "0"},
    )  # fmt: skip
    ET.SubElement(
        settings,
        "placement",
        # 3: curved along the line; flags 1: on the line; repeated every 60 mm
        {"placement": "3", "placementFlags": "1", "repeatDistance": "60",
         "repeatDistanceUnits": "MM", "maxCurvedCharAngleIn": "25",
         "maxCurvedCharAngleOut": "-25", "priority": "5", "layerType": "LineGeometry"},
    )  # fmt: skip
    ET.SubElement(
        settings,
        "rendering",
        {"drawLabels": "1", "obstacle": "1", "upsidedownLabels": "0", "mergeLines": "0",
         "displayAll": "0", "scaleVisibility": "0"},
    )  # fmt: skip


def _serialise(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + body + "\n"


def write_style(path, text: str, *, overwrite: bool = False) -> str:
    """Write the style ``text`` to ``path`` atomically; returns the path."""
    from tinbuild.io.write.atomic import atomic_output

    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "w", encoding="utf-8") as f:
            f.write(text)
    return os.fspath(path)
