"""The writers of a run: one small class per output kind, all behind one interface.

Each :class:`Output` knows ``targets()`` (every file it will write: the no-clobber check covers
them all), ``check()`` (its pre-flight checks, done once before any data is read) and
``write(built, progress)`` (the work, from the :class:`Built` data of the run; it returns what it
wrote, for the report). :func:`plan_outputs` turns a :class:`~tinbuild.job.Job`'s outputs into
writers, in the command's order of checks. Only the ``write`` methods import numpy or GDAL.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass
from typing import Any

from tinbuild import formats
from tinbuild.errors import ParameterError, opt

__all__ = [
    "Built",
    "DemOutput",
    "DxfOutput",
    "LandXMLOutput",
    "MeshOutput",
    "Output",
    "PreviewOutput",
    "VectorTinOutput",
    "plan_outputs",
]

log = logging.getLogger("tinbuild")


@dataclass
class Built:
    """What the steps before writing produced, handed to every writer."""

    tin: Any
    keep: Any
    crs: Any
    grid: Any = None
    dem: Any = None  # tinbuild.rasterize.DemSource of the grid (DEM outputs only)
    contours: Any = None
    contours_seconds: float = 0.0
    surface: Any = None  # the TIN whose z the attributes use (``value``: that value), or tin
    value: str | None = None  # the ``value`` the surface is of (None: z)

    def __post_init__(self):
        if self.surface is None:
            self.surface = self.tin


class Output:
    """One output file (and the files that go with it)."""

    kind = ""

    def __init__(self, path: str, driver: str, job):
        self.path = path
        self.driver = driver
        self.job = job

    def targets(self, contours: bool = True) -> list[str]:
        """Every file this output may write (``contours=False``: without contour siblings)."""
        return formats.output_targets(self.path, self.kind, self.driver)

    def check(self) -> None:
        """Pre-flight checks of this output alone (none by default)."""

    def write(self, built: Built, progress) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def written(self) -> list[str]:
        """The names to list as complete once :meth:`write` returned."""
        return [self.path]

    def products(self) -> list[str]:
        """The files a run always makes for this output (``skip_existing`` looks for them)."""
        return self.written()


class VectorTinOutput(Output):
    """The TIN's triangles (.shp .gpkg .geojson .fgb); contours as a layer or a sibling file;
    the QGIS styles: the triangles' ``.qml`` sidecar, or for a GeoPackage one default style per
    layer inside the file (its ``layer_styles`` table, no sidecar)."""

    kind = "vector"

    @property
    def contours_path(self) -> str | None:
        if self.job.contours is None or self.driver == "GPKG":
            return None
        return formats.contour_sibling(self.path)

    def targets(self, contours: bool = True) -> list[str]:
        out = super().targets()
        if self.job.qgis_style and self.driver != "GPKG":  # a GeoPackage holds its styles
            out.append(formats.style_sibling(self.path))
        if contours and self.contours_path is not None:
            out += formats.output_targets(self.contours_path, "vector", self.driver)
        return out

    def written(self) -> list[str]:
        return [self.path] + ([self.contours_path] if self.contours_path else [])

    def write(self, built: Built, progress) -> dict:
        from tinbuild.io.write.vector_out import write_tin

        job = self.job
        extra = []
        sibling = contextlib.nullcontext()
        if built.contours is not None:
            from tinbuild.io.write import contours_out

            if self.contours_path is None:
                extra.append(contours_out.contour_layer(built.contours))
            else:  # renamed into place together with the TIN, or not at all
                sibling = contours_out.contours_file(
                    self.contours_path,
                    built.contours,
                    crs=built.crs,
                    driver=self.driver,
                    overwrite=job.overwrite,
                )
        styles = None
        if job.qgis_style and self.driver == "GPKG":
            styles = self._layer_styles(built)
        with sibling:
            info = write_tin(
                self.path,
                built.tin,
                keep=built.keep,
                crs=built.crs,
                driver=job.driver and self.driver,
                overwrite=job.overwrite,
                progress=progress,
                extra_layers=extra,
                styles=styles,
                surface=built.surface,
                value=built.value,
            )
        info = dict(info or {})
        if built.contours is not None:
            info["contours"] = self._contours_info(built)
        if styles is not None:
            info["styles"] = [f"{self.path} layer_styles {name}" for name in styles]
            log.info("wrote the QGIS styles of %s into its layer_styles", self.path)
        elif job.qgis_style:
            info["styles"] = self._write_style(built)
        return info

    def _contours_info(self, built: Built) -> dict:
        import numpy as np

        c = built.contours
        return {
            "where": self.contours_path or f"{self.path} layer contours",
            "lines": len(c),
            "closed": int(np.count_nonzero(c.closed)),
            "levels": len(c.levels),
            "vertices": len(c.xy),
            "seconds": built.contours_seconds,
        }

    def _triangle_style(self, built: Built) -> str | None:
        """A graduated ramp on ``z_mean`` of the written triangles (None: no elevations)."""
        import numpy as np

        from tinbuild.io.write.qml import vector_style

        tin, keep = built.surface, built.keep
        triangles = tin.triangles if keep is None else tin.triangles[keep]
        z = np.ascontiguousarray(tin.points[:, 2])[triangles]
        z_mean = (z[:, 0] + z[:, 1] + z[:, 2]) / 3.0  # as tinbuild.attributes
        z_mean = z_mean[np.isfinite(z_mean)]
        if z_mean.size == 0:
            log.warning("%s has no elevations: no QGIS style for its triangles", self.path)
            return None
        return vector_style(float(z_mean.min()), float(z_mean.max()))

    def _write_style(self, built: Built) -> list[str]:
        """The triangles' style as the ``.qml`` sidecar of a single-layer output."""
        from tinbuild.io.write.qml import write_style

        style = self._triangle_style(built)
        if style is None:
            return []
        target = formats.style_sibling(self.path)
        write_style(target, style, overwrite=self.job.overwrite)
        log.info("wrote the QGIS style %s", target)
        return [target]

    def _layer_styles(self, built: Built) -> dict[str, str]:
        """Layer name -> style of every layer of the GeoPackage: triangles (the elevation
        ramp), edges (breaklines apart), hull (outline), nodes (points), contours (every fifth
        level thick and labelled)."""
        from tinbuild.io.write import qml

        styles = {}
        triangles = self._triangle_style(built)
        if triangles is not None:
            styles["triangles"] = triangles
        styles.update(nodes=qml.node_style(), edges=qml.edge_style(), hull=qml.hull_style())
        if built.contours is not None:
            from tinbuild.io.write.contours_out import CONTOUR_LAYER

            base = self.job.contour_base if self.job.contour_base is not None else 0.0
            styles[CONTOUR_LAYER] = qml.contour_style(self.job.contours, base)
        return styles


class DemOutput(Output):
    """A DEM (.tif .asc) with its ``also`` siblings and their styles; values come in windows
    from the run's :class:`~tinbuild.rasterize.DemSource`, this class only writes them."""

    kind = "raster"

    def targets(self, contours: bool = True) -> list[str]:
        job = self.job
        out = super().targets()
        if job.qgis_style:
            out.append(formats.style_sibling(self.path))
        for name in job.also:
            sibling = formats.derived_sibling(self.path, name)
            out += formats.output_targets(sibling, "raster", self.driver)
            if job.qgis_style:
                out.append(formats.style_sibling(sibling))
        return out

    def uncompressed_bytes(self, cells: int) -> int | None:
        """Bytes this DEM and its siblings take on disk when written uncompressed (an ESRI ASCII
        grid and its temporary GeoTIFF; a GeoTIFF with COMPRESS=NONE), else None (unknown)."""
        job = self.job
        item = 8 if job.dtype == "float64" else 4
        rasters = 1 + len(job.also)
        if self.driver == "AAIGrid":
            digits = 18 if job.dtype == "float64" else 10  # SIGNIFICANT_DIGITS + a separator
            return cells * (item + digits) * rasters
        if str(job.co.get("COMPRESS", "DEFLATE")).upper() == "NONE":
            return cells * item * rasters
        return None

    def products(self) -> list[str]:
        return [self.path] + [formats.derived_sibling(self.path, n) for n in self.job.also]

    def check(self) -> None:
        """What an ESRI ASCII grid cannot hold is a usage error, found before any work."""
        problem = formats.aaigrid_problem(
            self.path, self.driver, self.job.nodata, self.job.res, self.job.overviews
        )
        if problem is not None:
            raise ParameterError(*problem)

    def write(self, built: Built, progress) -> dict:
        from tinbuild.io.write.raster_out import write_windows

        job = self.job
        return write_windows(
            self.path,
            built.dem,
            driver=job.driver and self.driver,
            creation_options=job.co,
            overviews=job.overviews,
            overwrite=job.overwrite,
            progress=progress,
            qgis_style=job.qgis_style,
        )


class _ExportOutput(Output):
    """An export of the TIN's kept triangles by one writer function of io/."""

    def writer(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def write(self, built: Built, progress) -> dict:
        function, extra = self.writer()
        return function(self.path, built.tin, keep=built.keep, crs=built.crs,
                        overwrite=self.job.overwrite, progress=progress, **extra)  # fmt: skip


class LandXMLOutput(_ExportOutput):
    """A LandXML 1.2 surface (.xml .landxml)."""

    kind = "landxml"

    def writer(self):
        from tinbuild.io.write.landxml import write_landxml

        return write_landxml, {}


class MeshOutput(_ExportOutput):
    """A mesh (.ply .obj .2dm)."""

    kind = "mesh"

    def writer(self):
        from tinbuild.io.write.mesh import write_mesh

        return write_mesh, {"fmt": self.driver}


class DxfOutput(Output):
    """A DXF drawing (.dxf): the triangles as 3DFACEs, the contours as 3D polylines."""

    kind = "dxf"

    def write(self, built: Built, progress) -> dict:
        from tinbuild.io.write.dxf import write_dxf

        return write_dxf(self.path, built.tin, keep=built.keep, crs=built.crs,
                         overwrite=self.job.overwrite, progress=progress,
                         contours=built.contours)  # fmt: skip


class PreviewOutput(Output):
    """The hillshaded quick-look PNG of the run's first DEM (``preview``)."""

    kind = "preview"

    def __init__(self, path: str, job, dem: DemOutput):
        super().__init__(path, "PNG", job)
        self.dem = dem

    def targets(self, contours: bool = True) -> list[str]:
        return [self.path]

    def check(self) -> None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            from tinbuild.errors import OutputError

            raise OutputError(
                f"{opt('preview')} needs matplotlib, which is not installed "
                "(pip install matplotlib)",
                param="preview",
            ) from None

    def write(self, built: Built, progress) -> dict:
        from tinbuild.io.write.raster_out import write_preview

        info = write_preview(self.dem.path, self.path, overwrite=self.job.overwrite)
        return {"dem": self.dem.path, **info}


_CLASSES = {
    "vector": VectorTinOutput,
    "raster": DemOutput,
    "landxml": LandXMLOutput,
    "dxf": DxfOutput,
}


def _writer(job, path: str) -> Output:
    driver = job.driver
    if _cog_for_dems(job) and formats.output_kind(path, None)[0] != "raster":
        driver = None  # -f COG with several outputs names the DEMs' format only
    kind, driver = formats.output_kind(path, driver)
    return _CLASSES.get(kind, MeshOutput)(path, driver, job)


def _cog_for_dems(job) -> bool:
    return job.driver is not None and job.driver.lower() == "cog" and len(job.outputs) > 1


def _check_clashes(outputs: list[Output], message, contours: bool) -> None:
    owner_of: dict[str, str] = {}
    for o in outputs:
        for target in o.targets(contours):
            real = os.path.realpath(target)
            if real in owner_of and owner_of[real] != o.path:
                raise ParameterError("outputs", message(target, owner_of[real], o.path))
            owner_of[real] = o.path


def _contour_clash(target, first, second) -> str:
    return (
        f"{target} would be written twice (for {first} and for {second}): {opt('contours')} "
        "writes NAME_contours next to a .shp/.geojson/.fgb output"
    )


def _output_clash(target, first, second) -> str:
    return f"{target} would be written for both {first} and {second}; rename one output"


def plan_outputs(job, warn) -> list[Output]:
    """The writers of ``job.outputs`` (and its preview), checked in the command's order.

    ``warn(message)`` receives the warnings (options that do not apply). The outputs' folders
    are first put right where a killed run left them
    (:func:`tinbuild.io.write.atomic.recover_folder`:
    its half-done commits undone, its temporaries removed), so that what exists is checked
    after that.
    """
    _recover_folders(job)
    if job.driver is not None and len(job.outputs) > 1 and not _cog_for_dems(job):
        raise ParameterError(
            "driver", f"{opt('driver')} applies to a single output (or COG: to every DEM)"
        )
    resolved = [os.path.realpath(p) for p in job.outputs]
    if len(set(resolved)) != len(resolved):
        raise ParameterError("outputs", "the same output is given twice")
    outputs = [_writer(job, path) for path in job.outputs]
    _check_clashes(outputs, _output_clash, contours=False)  # contour siblings: below
    _check_grid_options(job, outputs)
    for o in outputs:
        o.check()
    dems = [o for o in outputs if isinstance(o, DemOutput)]
    _check_derived(job, bool(dems), warn)
    preview = _plan_preview(job, dems)
    _check_contours(job, outputs, warn)
    if job.inputs.count("-") > 1:  # (checked here to keep the command's order of messages)
        raise ParameterError("inputs", "standard input (-) can be read only once")
    if not dems:
        _warn_dem_only(job, warn)
    if preview is not None:
        others = {os.path.realpath(t) for o in outputs for t in o.targets()}
        if os.path.realpath(preview.path) in others:
            raise ParameterError("preview", f"{opt('preview')} cannot be an output")
        preview.check()
        outputs.append(preview)
    return outputs


def _recover_folders(job) -> None:
    from tinbuild.io.write.atomic import recover_folder

    paths = [*job.outputs, *([job.report] if job.report not in (None, "-") else [])]
    if job.preview is not None:
        paths.append(job.preview)
    for folder in dict.fromkeys(os.path.dirname(os.path.abspath(os.fspath(p))) for p in paths):
        recover_folder(folder)


def _check_grid_options(job, outputs) -> None:
    from tinbuild.grid import check_like

    check_like(job.like, job.res, job.bounds, job.tap)


def _check_derived(job, has_dem: bool, warn) -> None:
    if job.also and not has_dem:
        raise ParameterError(
            "also",
            f"{opt('also')} writes rasters next to a DEM; add a raster output "
            f"({opt('outputs')} dem.tif)",
        )
    for name, given, used, what in (
        ("z_factor", job.z_factor is not None, {"slope", "hillshade"}, "slope or hillshade"),
        ("azimuth", job.azimuth is not None, {"hillshade"}, "hillshade"),
        ("altitude", job.altitude is not None, {"hillshade"}, "hillshade"),
        ("slope_percent", job.slope_percent, {"slope"}, "slope"),
        ("zero_for_flat", job.zero_for_flat, {"aspect"}, "aspect"),
    ):
        if given and not used.intersection(job.also):
            warn(f"{opt(name)} only applies to {opt('also')} {what}; ignored")


def _plan_preview(job, dems) -> PreviewOutput | None:
    if job.preview is None:
        return None
    if not dems:
        raise ParameterError(
            "preview",
            f"{opt('preview')} draws a DEM; add a raster output ({opt('outputs')} dem.tif)",
        )
    if os.path.splitext(job.preview)[1].lower() != ".png":
        raise ParameterError("preview", f"{job.preview!r}: the quick-look is a .png file")
    return PreviewOutput(job.preview, job, dems[0])


def _check_contours(job, outputs, warn) -> None:
    if job.contours is None:
        if job.contour_base is not None:
            warn(f"{opt('contour_base')} only applies with {opt('contours')}; ignored")
        return
    if not any(isinstance(o, (VectorTinOutput, DxfOutput)) for o in outputs):
        raise ParameterError(
            "contours",
            "contours are lines: add a vector output (.gpkg, .shp, .geojson, .fgb) or a .dxf",
        )
    _check_clashes(outputs, _contour_clash, contours=True)


def _warn_dem_only(job, warn) -> None:
    dem_only = [
        opt(name)
        for name, given in (
            ("res", job.res is not None),
            ("bounds", job.bounds is not None),
            ("tap", job.tap),
            ("like", job.like is not None),
            ("co", bool(job.co)),
            ("overviews", job.overviews),
        )
        if given
    ]
    if dem_only:
        warn(f"{', '.join(dem_only)} only apply to a DEM output (.tif .asc); ignored")
