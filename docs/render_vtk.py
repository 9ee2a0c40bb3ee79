"""Render docs/demo_contacts_vtk.png: the demo's contact network as ParaView would show it.

    python docs/render_vtk.py            # needs the test extra's vtk wheel (offscreen, EGL/OSMesa)

Exports the embedded YADE history with ``fabric.io.to_vtk`` (all motions, ``motion_class``
from Type 3 rolling against sliding), reads the last snapshot's ``.vtu`` files back with
VTK's own XML reader and renders them headless: grains as translucent spheres of their
radius, contacts as tubes from p's centre to q's touching image coloured by class, and the
periodic cell's edges (boundary contacts stick out of it, to q's image).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from vtkmodules import (
    vtkRenderingFreeType,  # noqa: F401  (text)
    vtkRenderingOpenGL2,  # noqa: F401  (the OpenGL backend; offscreen via EGL or OSMesa)
)
from vtkmodules.vtkCommonCore import vtkLookupTable, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersCore import vtkGlyph3D, vtkTubeFilter
from vtkmodules.vtkFiltersGeometry import vtkGeometryFilter
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkIOImage import vtkPNGWriter
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader
from vtkmodules.vtkRenderingAnnotation import vtkAxesActor, vtkLegendBoxActor
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkPolyDataMapper,
    vtkRenderer,
    vtkRenderWindow,
    vtkTextActor,
    vtkWindowToImageFilter,
)

import fabric
from fabric.data import load_sample
from fabric.demo import shear_strain

CLASSES = {0: ("predominantly rolling", (0.90, 0.45, 0.05)), 1: ("predominantly sliding", (0.12, 0.40, 0.75)),
           2: ("quiescent", (0.65, 0.65, 0.65)), -1: ("no class", (0.0, 0.0, 0.0))}


def read(path):
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    surface = vtkGeometryFilter()  # unstructured grid -> polydata for the filters below
    surface.SetInputConnection(reader.GetOutputPort())
    surface.Update()
    return surface.GetOutput()


def cell_edges(cell: np.ndarray, origin: np.ndarray) -> vtkPolyData:
    """The 12 edges of the periodic cell (columns of ``cell`` are its base vectors)."""
    corners = [origin + cell @ np.array(c, float) for c in np.ndindex(2, 2, 2)]
    points, lines = vtkPoints(), vtkCellArray()
    for c in corners:
        points.InsertNextPoint(*c)
    for a, ca in enumerate(np.ndindex(2, 2, 2)):
        for b, cb in enumerate(np.ndindex(2, 2, 2)):
            if a < b and sum(x != y for x, y in zip(ca, cb)) == 1:
                lines.InsertNextCell(2, (a, b))
    edges = vtkPolyData()
    edges.SetPoints(points)
    edges.SetLines(lines)
    return edges


def render(out: Path, snapshot: int = -1, size=(1100, 900)) -> Path:
    ds = load_sample()
    t = snapshot % ds.sizes["time"]
    gamma = float(shear_strain(ds)[t])
    with tempfile.TemporaryDirectory() as tmp:
        fabric.io.to_vtk(fabric.decompose(ds), tmp, time=slice(float(ds.time[t]), float(ds.time[t])))
        grains, contacts = read(Path(tmp) / f"particles_{t:06d}.vtu"), read(Path(tmp) / f"contacts_{t:06d}.vtu")

    renderer = vtkRenderer()
    renderer.SetBackground(1, 1, 1)

    sphere = vtkSphereSource()
    sphere.SetThetaResolution(24)
    sphere.SetPhiResolution(16)
    grains.GetPointData().SetActiveScalars("radius")
    glyphs = vtkGlyph3D()  # a unit sphere scaled by each grain's radius
    glyphs.SetInputData(grains)
    glyphs.SetSourceConnection(sphere.GetOutputPort())
    glyphs.SetScaleModeToScaleByScalar()
    glyphs.SetScaleFactor(2.0)  # the source's diameter is 1
    glyphs.SetColorModeToColorByScale()
    grain_mapper = vtkPolyDataMapper()
    grain_mapper.SetInputConnection(glyphs.GetOutputPort())
    grain_mapper.ScalarVisibilityOff()
    grain_actor = vtkActor()
    grain_actor.SetMapper(grain_mapper)
    grain_actor.GetProperty().SetColor(0.80, 0.78, 0.72)
    grain_actor.GetProperty().SetOpacity(0.18)
    renderer.AddActor(grain_actor)

    radius = float(np.median(ds["radius"].values[t]))
    tubes = vtkTubeFilter()
    tubes.SetInputData(contacts)
    tubes.SetRadius(0.12 * radius)
    tubes.SetNumberOfSides(12)
    lut = vtkLookupTable()
    lut.SetNumberOfTableValues(4)
    lut.SetTableRange(-1, 2)
    for code, (_, rgb) in CLASSES.items():
        lut.SetTableValue(code + 1, *rgb, 1.0)
    lut.Build()
    tube_mapper = vtkPolyDataMapper()
    tube_mapper.SetInputConnection(tubes.GetOutputPort())
    tube_mapper.SetScalarModeToUseCellFieldData()
    tube_mapper.SelectColorArray("motion_class")
    tube_mapper.SetLookupTable(lut)
    tube_mapper.SetScalarRange(-1, 2)
    tube_mapper.ScalarVisibilityOn()
    tube_actor = vtkActor()
    tube_actor.SetMapper(tube_mapper)
    renderer.AddActor(tube_actor)

    box_mapper = vtkPolyDataMapper()
    box_mapper.SetInputData(cell_edges(ds["cell"].values[t], ds["origin"].values[t]))
    box_actor = vtkActor()
    box_actor.SetMapper(box_mapper)
    box_actor.GetProperty().SetColor(0.2, 0.2, 0.2)
    box_actor.GetProperty().SetLineWidth(2)
    renderer.AddActor(box_actor)

    classes = contacts.GetCellData().GetArray("motion_class")
    codes = np.array([classes.GetValue(k) for k in range(classes.GetNumberOfTuples())])
    legend = vtkLegendBoxActor()
    shown = [c for c in (0, 1, 2) if (codes == c).any()]
    legend.SetNumberOfEntries(len(shown))
    for k, code in enumerate(shown):
        name, rgb = CLASSES[code]
        legend.SetEntry(k, vtkPolyData(), f"{name} ({int((codes == code).sum())})", rgb)
    legend.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
    legend.GetPositionCoordinate().SetValue(0.02, 0.02)
    legend.GetPosition2Coordinate().SetValue(0.36, 0.13)
    legend.GetEntryTextProperty().SetColor(0, 0, 0)
    legend.UseBackgroundOff()
    legend.BorderOff()
    renderer.AddViewProp(legend)

    title = vtkTextActor()
    title.SetInput(f"Contact network of the embedded YADE simple-shear history, shear strain {gamma:.3f}\n"
                   f"{len(codes)} contacts from p's centre to q's periodic image, coloured by Type 3 "
                   f"rolling vs sliding; grains translucent, periodic cell outlined")
    title.GetTextProperty().SetFontSize(17)
    title.GetTextProperty().SetColor(0, 0, 0)
    title.SetPosition(12, size[1] - 52)
    renderer.AddViewProp(title)

    camera = renderer.GetActiveCamera()
    centre = ds["origin"].values[t] + 0.5 * ds["cell"].values[t].sum(axis=1)
    camera.SetFocalPoint(*centre)
    camera.SetPosition(*(centre + np.array([0.35, -0.55, 1.0]) * 0.05))
    camera.SetViewUp(0, 1, 0)
    renderer.ResetCamera()
    camera.Zoom(1.25)

    # x, y, z triad in the corner, seen from the same direction as the scene
    triad = vtkRenderer()
    triad.SetViewport(0.82, 0.0, 1.0, 0.2)
    triad.SetBackground(1, 1, 1)
    axes = vtkAxesActor()
    for caption in (axes.GetXAxisCaptionActor2D(), axes.GetYAxisCaptionActor2D(), axes.GetZAxisCaptionActor2D()):
        caption.GetCaptionTextProperty().SetColor(0, 0, 0)
        caption.GetCaptionTextProperty().ShadowOff()
    triad.AddActor(axes)
    view = triad.GetActiveCamera()
    view.SetPosition(*(np.array(camera.GetPosition()) - np.array(camera.GetFocalPoint())))
    view.SetFocalPoint(0, 0, 0)
    view.SetViewUp(*camera.GetViewUp())
    triad.ResetCamera()

    window = vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetMultiSamples(8)
    window.AddRenderer(renderer)
    window.AddRenderer(triad)
    window.SetSize(*size)
    window.Render()
    grab = vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.Update()
    writer = vtkPNGWriter()
    writer.SetFileName(str(out))
    writer.SetInputConnection(grab.GetOutputPort())
    writer.Write()
    # 128 colours: the same picture in a quarter of the bytes
    from PIL import Image

    Image.open(out).convert("RGB").quantize(colors=128, dither=Image.Dither.NONE).save(out, optimize=True)
    return out


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "demo_contacts_vtk.png"
    print(render(target))
