"""What the tinbuild algorithms share: the point and breakline inputs, running the command, turning
its messages into Processing feedback, and loading the outputs with their styles."""

from __future__ import annotations

import os
import re
import shlex
import uuid

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsFeatureRequest,
    QgsFeatureSink,
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingFeatureSourceDefinition,
    QgsProcessingLayerPostProcessorInterface,
    QgsProcessingParameterCrs,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterMultipleLayers,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
    QgsProcessingUtils,
    QgsProperty,
    QgsProviderRegistry,
    QgsVectorFileWriter,
    QgsVectorLayer,
)
from qgis.PyQt.QtGui import QIcon

from . import runner

ICON = os.path.join(os.path.dirname(__file__), "icon.svg")
SETTING = "TINBUILD_EXE"
#: The vector formats the command reads (points and breaklines) by their extension.
VECTOR_READS = ("gpkg", "shp", "geojson", "fgb")


def executable_setting() -> str:
    """The TINBUILD_EXE Processing setting; without one, the environment variable of that name
    (empty: look for ``tinbuild`` on PATH)."""
    value = None
    try:
        from processing.core.ProcessingConfig import ProcessingConfig

        value = ProcessingConfig.getSetting(SETTING)
    except ImportError:  # a script without the Processing plugin on its path
        from qgis.core import QgsSettings

        value = QgsSettings().value(f"Processing/Configuration/{SETTING}", "")
    return str(value or os.environ.get(SETTING, "") or "")


def style_of(path: str) -> str:
    """The QGIS style tinbuild's ``--qgis-style`` writes next to ``path``: ``stem.qml``."""
    return os.path.splitext(path)[0] + ".qml"


def sibling(path: str, name: str) -> str:
    """``dir/stem_name.ext``: the command's derived-raster and contour file names."""
    stem, ext = os.path.splitext(path)
    return f"{stem}_{name}{ext}"


class StyleLoader(QgsProcessingLayerPostProcessorInterface):
    """Applies a ``.qml`` style to a result layer once Processing has loaded it (a GeoPackage
    layer: its default style from the file's ``layer_styles``)."""

    #: Processing keeps only a pointer: the Python objects must outlive the run.
    _alive: list[StyleLoader] = []

    def __init__(self, qml: str):
        super().__init__()
        self.qml = qml

    @classmethod
    def create(cls, qml: str) -> StyleLoader:
        loader = cls(qml)
        cls._alive.append(loader)
        return loader

    def postProcessLayer(self, layer, context, feedback):
        if not os.path.isfile(self.qml):
            # a GeoPackage carries its layers' default styles inside (layer_styles)
            if layer.source().split("|")[0].lower().endswith(".gpkg"):
                layer.loadDefaultStyle()
                layer.triggerRepaint()
            return
        message, ok = layer.loadNamedStyle(self.qml)
        if not ok:
            feedback.pushWarning(f"could not apply the style {self.qml}: {message}")
        layer.triggerRepaint()


def _static_string(value) -> str | None:
    """A parameter value that is a plain string (a path typed or passed by a script)."""
    if isinstance(value, QgsProcessingFeatureSourceDefinition):
        if value.selectedFeaturesOnly or value.featureLimit != -1:
            return None
        value = value.source
    if isinstance(value, QgsProperty):
        if value.propertyType() != QgsProperty.StaticProperty:
            return None
        value = value.staticValue()
    return value if isinstance(value, str) else None


def existing_file(value) -> str | None:
    text = _static_string(value)
    if text and os.path.isfile(text):
        return os.path.abspath(text)
    return None


def layer_file(layer: QgsVectorLayer) -> str | None:
    """The file the command can read for ``layer`` as it is: an OGR layer of a format the
    command reads, the only layer of its file, without a filter. None: it must be exported."""
    if layer is None or layer.providerType() != "ogr" or layer.subsetString():
        return None
    parts = QgsProviderRegistry.instance().decodeUri("ogr", layer.source())
    path = parts.get("path") or ""
    extension = os.path.splitext(path)[1].lower().lstrip(".")
    if not os.path.isfile(path) or extension not in VECTOR_READS:
        return None
    if (parts.get("layerName") or parts.get("layerId") is not None) and len(
        layer.dataProvider().subLayers()
    ) > 1:
        return None
    return os.path.abspath(path)


class TinbuildAlgorithm(QgsProcessingAlgorithm):
    """A tinbuild run: subclasses declare their own parameters and command arguments."""

    NAME = ""
    DISPLAY = ""
    HELP = ""
    #: parameter -> the command option it becomes (to name the parameter in the command's errors)
    OPTIONS = {
        "Z_FIELD": "--z",
        "CRS": "--crs",
        "BREAKLINES": "--breaklines",
        "SOFT_BREAKLINES": "--soft-breaklines",
        "MAX_EDGE": "--max-edge",
        "CONCAVITY": "--concavity",
        "Z_TOLERANCE": "--z-tolerance",
    }

    def __init__(self, options: dict | None = None):
        super().__init__()
        self.options = dict(options or {})  # the command's --help: option -> help text

    def createInstance(self):
        return type(self)(self.options)

    def name(self):
        return self.NAME

    def displayName(self):
        return self.DISPLAY

    def shortHelpString(self):
        """The algorithm's help, then each parameter's (its name is what scripts pass)."""
        items = "".join(
            f"<dt><b>{p.name()}</b>: {p.description()}</dt><dd>{p.help()}</dd>"
            for p in self.parameterDefinitions()
            if p.help()
        )
        return f"{self.HELP}<h3>Parameters</h3><dl>{items}</dl>" if items else self.HELP

    def icon(self):
        return QIcon(ICON)

    def tags(self):
        return ["tin", "delaunay", "dem", "breaklines", "interpolation", "triangulation", "lidar"]

    # --- parameters -----------------------------------------------------------------------

    def add_point_parameters(self):
        """INPUT, Z_FIELD, BREAKLINES, SOFT_BREAKLINES, MAX_EDGE, CONCAVITY, Z_TOLERANCE (and CRS,
        advanced)."""
        self.add(
            QgsProcessingParameterFeatureSource(
                "INPUT",
                "Points (layer or file: .csv .txt .xyz, .las .laz, .gpkg .shp ...)",
                [QgsProcessing.TypeVectorPoint],
            ),
            "One or more elevation points: a point layer (its selection when 'Selected features "
            "only' is ticked), or a file the command reads itself: delimited text (the x/y/z "
            "columns are found from the header; a .prj next to it gives its CRS), LAS/LAZ lidar, "
            "vector points.",
        )
        self.add(
            QgsProcessingParameterField(
                "Z_FIELD", "Elevation field (z)", parentLayerParameterName="INPUT", optional=True
            ),
            "The z column of text input, by header name or 1-based index; for vector points, "
            "take z from this attribute instead of the geometry's Z.",
        )
        for name, label, help_text in (
            (
                "BREAKLINES",
                "Hard breaklines",
                "Lines the TIN must follow, where the surface breaks: ridges, kerbs, the top of a "
                "bank. Each segment becomes a chain of TIN edges (constrained Delaunay); a line "
                "without Z takes the z of the points' surface.",
            ),
            (
                "SOFT_BREAKLINES",
                "Soft breaklines",
                "Lines the TIN must follow where the surface does not break, such as a road "
                "centreline (kept as 'soft' in the edges' constraint field).",
            ),
        ):
            self.add(
                QgsProcessingParameterMultipleLayers(
                    name, label, QgsProcessing.TypeVectorLine, optional=True
                ),
                help_text,
            )
        self.add(
            QgsProcessingParameterString(
                "MAX_EDGE", "Maximum edge length (length or auto)", optional=True
            ),
            "Drops every triangle with a 2D edge longer than this, wherever it is: besides the "
            "hull's slivers, lakes and other voids inside the data become holes in the TIN and "
            "NODATA in a DEM (as PDAL, WhiteboxTools, LAStools -kill and lidR mean it). 'auto' "
            "is 5 x the median edge length, the typical point spacing. Empty: no such limit.",
        )
        if "--concavity" in self.options:  # only where the command has it
            self.add(
                QgsProcessingParameterString(
                    "CONCAVITY",
                    "Concavity: peel long boundary edges (length or auto)",
                    optional=True,
                ),
                "Peels triangles from the outside inwards while their side on the boundary is "
                "longer than this, so that the outline follows the data; interior triangles "
                "stay, however long their edges (LAStools -concavity). 'auto' as for the "
                "maximum edge length. Both may be given: the peel first.",
            )
        self.add_simplify_parameter()

    def add_simplify_parameter(self):
        """Z_TOLERANCE, where the command has --z-tolerance."""
        if "--z-tolerance" not in self.options:
            return
        self.add(
            QgsProcessingParameterNumber(
                "Z_TOLERANCE",
                "Simplify: vertical tolerance (z units)",
                QgsProcessingParameterNumber.Double,
                optional=True,
                minValue=0.0,
            ),
            "Keeps only the points the TIN needs so that every input point lies within this "
            "vertical distance of it (greedy insertion, the worst-fitting point first, checked "
            "against every point; breaklines kept whole), as ArcGIS Decimate TIN Nodes' "
            "z_tolerance. Empty: every point.",
        )

    def add_crs_parameter(self):
        self.add(
            QgsProcessingParameterCrs(
                "CRS", "CRS of the points (overrides the file's)", optional=True
            ),
            "The CRS of the input; it wins over the file's CRS (with a warning when they "
            "disagree). Empty: the file's or the layer's CRS.",
            advanced=True,
        )

    def add(self, parameter, help_text: str = "", advanced: bool = False):
        if help_text:
            parameter.setHelp(help_text)
        if advanced:
            parameter.setFlags(parameter.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
        self.addParameter(parameter)
        return parameter

    # --- arguments ------------------------------------------------------------------------

    def point_arguments(self, parameters, context, feedback, temp: list[str]) -> list[str]:
        args = [self.input_file(parameters, context, feedback, temp)]
        z = self.parameterAsString(parameters, "Z_FIELD", context)
        if z:
            args += ["--z", z]
        crs = self.parameterAsCrs(parameters, "CRS", context)
        if parameters.get("CRS") is not None and crs.isValid():
            args += ["--crs", crs.authid() or crs.toWkt(QgsCoordinateReferenceSystem.WKT_PREFERRED)]
        for name in ("BREAKLINES", "SOFT_BREAKLINES"):
            for path in self.line_files(parameters, name, context, feedback, temp):
                args += [self.OPTIONS[name], path]
        for name in ("MAX_EDGE", "CONCAVITY"):
            if name == "CONCAVITY" and "--concavity" not in self.options:
                continue
            value = self.parameterAsString(parameters, name, context).strip()
            if value:
                args += [self.OPTIONS[name], value]
        if parameters.get("Z_TOLERANCE") is not None and "--z-tolerance" in self.options:
            tolerance = self.parameterAsDouble(parameters, "Z_TOLERANCE", context)
            args += ["--z-tolerance", repr(float(tolerance))]
        return args

    def input_file(self, parameters, context, feedback, temp: list[str]) -> str:
        """INPUT as a file for the command: a file path as it is, a layer by its source, a
        selection or any other layer written to a temporary GeoPackage first."""
        raw = parameters.get("INPUT")
        path = existing_file(raw)
        if path:
            return path
        selection = isinstance(raw, QgsProcessingFeatureSourceDefinition) and (
            raw.selectedFeaturesOnly or raw.featureLimit != -1
        )
        if not selection:
            path = layer_file(self.parameterAsVectorLayer(parameters, "INPUT", context))
            if path:
                return path
        source = self.parameterAsSource(parameters, "INPUT", context)
        if source is None:
            raise QgsProcessingException(self.invalidSourceError(parameters, "INPUT"))
        return export(source, context, feedback, temp)

    def line_files(self, parameters, name, context, feedback, temp: list[str]) -> list[str]:
        """A line-layer parameter as files for the command (layers by their source, or
        exported as INPUT is)."""
        raw = parameters.get(name) or []
        count = len(raw) if isinstance(raw, (list, tuple)) else 1
        layers = self.parameterAsLayerList(parameters, name, context)
        if len(layers) != count:
            raise QgsProcessingException(f"{name}: cannot read every layer of {raw!r}")
        files = []
        for layer in layers:
            if not isinstance(layer, QgsVectorLayer):
                raise QgsProcessingException(f"{name}: {layer.name()} is not a vector layer")
            files.append(layer_file(layer) or export(layer, context, feedback, temp))
        return files

    # --- running --------------------------------------------------------------------------

    def run_command(self, args: list[str], context, feedback, outputs: int = 1):
        """Run ``tinbuild ARGS --overwrite --qgis-style --progress -v``; the command's messages
        become feedback, its error a QgsProcessingException."""
        exe = runner.find_executable(executable_setting())
        argv = [exe, *args, "--overwrite", "--qgis-style", "--progress", "-v"]
        feedback.pushCommandInfo(" ".join(shlex.quote(a) for a in argv))
        callbacks = runner.Callbacks(
            progress=feedback.setProgress,
            warning=feedback.pushWarning,
            info=feedback.pushInfo,
            is_canceled=feedback.isCanceled,
        )
        try:
            return runner.run(argv, callbacks, outputs=outputs)
        except runner.CommandCancelled as exc:
            raise QgsProcessingException(exc.message) from None
        except runner.CommandError as exc:
            raise QgsProcessingException(self.explain(exc.message)) from None

    def explain(self, message: str) -> str:
        """The command's message, with the parameter it names (``'--res'`` -> RESOLUTION)."""
        named = [
            p
            for p, option in self.OPTIONS.items()
            if re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", message)
        ]
        return f"{message} [parameter {', '.join(named)}]" if named else message

    def processAlgorithm(self, parameters, context, feedback):
        temp: list[str] = []
        try:
            if feedback.isCanceled():
                raise QgsProcessingException("Canceled: nothing written.")
            return self.build(parameters, context, feedback, temp)
        finally:
            remove_files(temp)

    def build(self, parameters, context, feedback, temp: list[str]) -> dict:
        raise NotImplementedError

    # --- results --------------------------------------------------------------------------

    def load_with_styles(self, context, output: str, layers: list[tuple[str, str, str, str]]):
        """If Processing will load ``output``, load ``layers`` instead: (source, what is added to
        the layer name, output name, style file) each, styled once loaded."""
        if not context.willLoadLayerOnCompletion(output):
            return
        details = context.layerToLoadOnCompletionDetails(output)
        project = details.project
        pending = dict(context.layersToLoadOnCompletion())
        pending.pop(output, None)
        for source, suffix, output_name, qml in layers:
            name = f"{details.name} {suffix}".strip()
            entry = QgsProcessingContext.LayerDetails(name, project, output_name)
            entry.forceName = True
            entry.setPostProcessor(StyleLoader.create(qml))
            pending[source] = entry
        context.setLayersToLoadOnCompletion(pending)


def export(source, context, feedback, temp: list[str]) -> str:
    """Write ``source`` (a feature source: a selection, a memory layer, a database table) to a
    temporary GeoPackage the command can read; its path is added to ``temp``."""
    path = os.path.join(QgsProcessingUtils.tempFolder(), f"tinbuild_{uuid.uuid4().hex}.gpkg")
    options = QgsVectorFileWriter.SaveVectorOptions()
    options.driverName = "GPKG"
    fields = source.fields()
    if fields.lookupField("fid") >= 0:  # a text 'fid' column cannot be the GeoPackage's key
        options.layerOptions = ["FID=tinbuild_fid"]
    writer = QgsVectorFileWriter.create(
        path, fields, source.wkbType(), source.sourceCrs(), context.transformContext(), options
    )
    temp.append(path)
    if writer.hasError() != QgsVectorFileWriter.NoError:
        raise QgsProcessingException(f"cannot write {path}: {writer.errorMessage()}")
    request = QgsFeatureRequest()
    for feature in source.getFeatures(request):
        if feedback.isCanceled():
            break
        writer.addFeature(feature, QgsFeatureSink.FastInsert)
    del writer  # closes the file
    if feedback.isCanceled():
        raise QgsProcessingException("Canceled: nothing written.")
    feedback.pushInfo(f"wrote the layer to {path} for the command")
    return path


def remove_files(paths: list[str]) -> None:
    for path in paths:
        for name in (path, path + "-wal", path + "-shm", path + "-journal"):
            try:
                os.remove(name)
            except FileNotFoundError:
                pass
