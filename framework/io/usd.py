"""USD export: the target mesh with its ARKit shapes as UsdSkel blend shapes (usd-core).

Layout (what Apple's and Pixar's tools read): ``/Root`` (SkelRoot) holds ``Skel`` (a Skeleton
with no joints and an animation of blend-shape weights, zero by default) and ``Head`` (the Mesh,
polygons as given) whose children ``Head/<arkitName>`` are UsdSkel.BlendShape prims with
point offsets (only the points a shape moves, with their ``pointIndices``, where that is smaller).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .morphs import moving_vertices


def _pxr():
    try:
        from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt
    except ImportError:
        raise ImportError("USD export needs usd-core: pip install usd-core") from None
    return Sdf, Usd, UsdGeom, UsdSkel, Vt


def write_usd(path, vertices, polygons, targets: dict[str, np.ndarray], up_axis: str = "Y",
              meters_per_unit: float | None = None, parts=()) -> None:
    """Write a .usda/.usdc/.usd file (atomically).

    Args:
        vertices: (V, 3) neutral positions.
        polygons: (F, K) vertex ids, -1 pads.
        targets: ARKit name -> (V, 3) offsets from the neutral.
        up_axis: "Y" or "Z".
        meters_per_unit: the stage's unit (0.01 for centimetres; None leaves USD's default).
        parts: (prim name, vertices, polygons, targets) of more meshes, each ``/Root/<name>``
            with its own blend shapes (teeth, eyes ... of a whole head), bound to the same skeleton.
    """
    Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    stage = Usd.Stage.CreateNew(str(tmp))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    if meters_per_unit:
        UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    root = UsdSkel.Root.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    names = list(targets)
    for prim, V, P, T in [("Head", vertices, polygons, targets)] + list(parts):
        mesh = UsdGeom.Mesh.Define(stage, f"/Root/{prim}")
        P = np.asarray(P)
        counts = (P >= 0).sum(1)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(V, np.float32)))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(P[P >= 0].astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        own = list(T)
        paths = []
        for n in own:
            bs = UsdSkel.BlendShape.Define(stage, f"/Root/{prim}/{n}")
            d = np.ascontiguousarray(T[n], np.float32)
            # a shape that moves few points (a face's on a whole body, a blink on the teeth) keeps
            # only those, as UsdSkel's pointIndices allow: lossless, and 4 + 12 bytes a point
            moving = moving_vertices(d)
            if 16 * len(moving) < 12 * len(d):
                # one that moves nothing: one zero offset, not empty lists (UsdSkel takes those too, but
                # a reader that tests the length of pointIndices, as read_usd_blendshapes does, takes
                # an empty one as not given and the empty offsets as the whole shape)
                moving = moving if len(moving) else np.zeros(1, np.int64)
                bs.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moving.astype(np.int32)))
                d = np.ascontiguousarray(d[moving])
            bs.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(d))
            paths.append(bs.GetPrim().GetPath())
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateBlendShapesAttr(own)
        binding.CreateBlendShapeTargetsRel().SetTargets(paths)
        binding.CreateSkeletonRel().SetTargets([skel.GetPrim().GetPath()])
        names += [n for n in own if n not in names]
    anim = UsdSkel.Animation.Define(stage, "/Root/Skel/Weights")
    anim.CreateBlendShapesAttr(names)
    anim.CreateBlendShapeWeightsAttr(Vt.FloatArray.FromNumpy(np.zeros(len(names), np.float32)))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPrim().GetPath()])
    stage.GetRootLayer().Save()
    del stage
    os.replace(tmp, path)


def read_usd_blendshapes(path, prim: str = "Head") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(neutral (V, 3), {name: offsets (V, 3)}) of mesh ``/Root/<prim>`` of a file written by
    :func:`write_usd`."""
    Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/Root/{prim}"))
    V = np.array(mesh.GetPointsAttr().Get(), np.float32)
    binding = UsdSkel.BindingAPI(mesh.GetPrim())
    names = list(binding.GetBlendShapesAttr().Get())
    targets = binding.GetBlendShapeTargetsRel().GetTargets()
    out = {}
    for n, t in zip(names, targets):
        bs = UsdSkel.BlendShape(stage.GetPrimAtPath(t))
        d = np.array(bs.GetOffsetsAttr().Get(), np.float32).reshape(-1, 3)
        ids = bs.GetPointIndicesAttr().Get()
        if ids is not None and len(ids):
            full = np.zeros_like(V)
            full[np.asarray(ids, np.int64)] = d
            d = full
        out[n] = d
    return V, out
