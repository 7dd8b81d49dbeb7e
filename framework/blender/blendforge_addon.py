"""blendforge for Blender: the 52 ARKit shape keys of the active mesh, made by blendforge.

A panel in the 3D view's sidebar (N, tab "blendforge") on the active mesh object: a source (the
ICT FaceKit head that ships with blendforge, or a character file), a backend (default: the most
accurate measured), Run. The job runs in a background process (blendforge's own Python, the one
that built this add-on) with a progress bar in the panel; when it ends, the mesh gets the shape
keys named exactly as ARKit names them (``eyeBlinkLeft`` ... ``tongueOut``: Live Link Face and
Perfect Sync read them), and the mesh's own shape keys are the rig the backend learns from.

Landmarks: after a run, the 68 face landmarks the run used are empties under the mesh
("blendforge landmarks"); move one onto the right spot and Run again: each empty is snapped to
its nearest vertex and passed as the character's ``landmarks.json``. Delete the collection to let
blendforge find them again.

This file imports only ``bpy`` and the standard library: the work runs in blendforge's Python.
Blender's Z-up axes are turned into blendforge's Y-up (x, z, -y) on the way out and back.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import bpy

bl_info = {
    "name": "blendforge ARKit blendshapes",
    "author": "blendforge",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "View3D > Sidebar > blendforge",
    "description": "Generates the 52 ARKit shape keys of a stylized head from a source head that has them",
    "category": "Animation",
}

BACKENDS = [
    ("blend", "blend (most accurate)", "Mean of rig_regions and the learned pipeline, shape by shape (about a minute)"),
    ("rig_regions", "rig_regions (fast)", "The target's own shape keys where they hold, geometry elsewhere"),
    ("rig_dictionary", "rig_dictionary", "Refines a geometric transfer with the target's own shape keys"),
    ("deformation_transfer", "deformation_transfer", "Sumner-Popovic deformation transfer"),
    ("wrap", "wrap", "Surface wrap of the source's offsets"),
    ("latent", "latent (the seed paper's)", "VAE latent spaces and an MLP converter (minutes)"),
]
LANDMARKS = "blendforge landmarks"
#: progress milestones: a line that starts with the key means at least this much is done
MILESTONES = [("blendforge: ", 0.05), ("  found on renders", 0.25), ("blendforge: {backend}:", 0.35),
              ("wrote ", 0.95)]


def _installation() -> dict:
    """Where blendforge lives: the file the zip builder wrote beside this one, else the environment."""
    here = Path(__file__).with_name("blendforge_install.json")
    info = json.loads(here.read_text()) if here.exists() else {}
    return {"python": os.environ.get("BLENDFORGE_PYTHON") or info.get("python", ""),
            "run_py": os.environ.get("BLENDFORGE_RUN_PY") or info.get("run_py", "")}


# ---- mesh <-> character folder -------------------------------------------------------------------

def to_yup(co) -> tuple[float, float, float]:
    return (co[0], co[2], -co[1])


def from_yup(x: float, y: float, z: float) -> tuple[float, float, float]:
    return (x, -z, y)


def _obj_text(coords, faces=None) -> str:
    lines = ["v %.9g %.9g %.9g\n" % c for c in coords]
    for f in faces or []:
        lines.append("f " + " ".join(str(i + 1) for i in f) + "\n")
    return "".join(lines)


def export_character(obj, folder: Path) -> dict:
    """Write ``obj`` as a blendforge character folder: neutral.obj (the basis, vertex order kept),
    blendshapes/<key>.obj for every other shape key (ARKit names are kept as the artist's, others
    are the rig), landmarks.json from the landmark empties. Returns what was written."""
    mesh = obj.data
    folder.mkdir(parents=True, exist_ok=True)
    keys = mesh.shape_keys.key_blocks if mesh.shape_keys else []
    basis = keys[0].data if len(keys) else mesh.vertices
    neutral = [to_yup(v.co) for v in basis]
    faces = [tuple(p.vertices) for p in mesh.polygons]
    (folder / "neutral.obj").write_text(_obj_text(neutral, faces))
    written = []
    if len(keys) > 1:
        (folder / "blendshapes").mkdir(exist_ok=True)
        for kb in list(keys)[1:]:
            name = "".join(c if c.isalnum() or c in "._-" else "_" for c in kb.name)
            (folder / "blendshapes" / f"{name}.obj").write_text(_obj_text([to_yup(v.co) for v in kb.data]))
            written.append(kb.name)
    lm = read_landmark_empties(obj, neutral)
    if lm is not None:
        (folder / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": lm}))
    (folder / "character.json").write_text(json.dumps({"units": "m"}))
    return {"vertices": len(neutral), "faces": len(faces), "shape_keys": written, "landmarks": lm is not None}


def read_obj(path: Path) -> tuple[list[tuple[float, float, float]], list[list[int]]]:
    """Vertices (file order) and faces (0-based vertex ids) of an OBJ blendforge wrote."""
    V, F = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                x, y, z = line.split()[1:4]
                V.append((float(x), float(y), float(z)))
            elif line.startswith("f "):
                F.append([int(c.split("/")[0]) - 1 for c in line.split()[1:]])
    return V, F


def apply_shapes(obj, run_dir: Path) -> list[str]:
    """Every ``run_dir/blendshapes/<arkitName>.obj`` as a shape key of ``obj`` (replaced when it
    exists), in ARKit order as arkit_mapping.json lists them."""
    mesh = obj.data
    if mesh.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    mapping = json.loads((run_dir / "arkit_mapping.json").read_text())
    names = [s["arkit"] for s in mapping["shapes"]]
    for n in names:
        V, _ = read_obj(run_dir / "blendshapes" / f"{n}.obj")
        if len(V) != len(mesh.vertices):
            raise RuntimeError(f"{n}.obj has {len(V)} vertices, the mesh {len(mesh.vertices)}")
        kb = mesh.shape_keys.key_blocks.get(n) or obj.shape_key_add(name=n, from_mix=False)
        flat = [c for v in V for c in from_yup(*v)]
        kb.data.foreach_set("co", flat)
        kb.value = 0.0
    mesh.update()
    return names


def read_landmark_empties(obj, neutral) -> list[int] | None:
    """68 vertex ids from the landmark empties under ``obj`` (each snapped to its nearest vertex;
    -1 where an empty is missing), or None when there are none."""
    coll = bpy.data.collections.get(LANDMARKS)
    if coll is None:
        return None
    empties = [o for o in coll.objects if o.parent == obj and o.get("blendforge_landmark") is not None]
    if not empties:
        return None
    from mathutils.kdtree import KDTree

    tree = KDTree(len(neutral))
    for i, v in enumerate(neutral):
        tree.insert(v, i)
    tree.balance()
    ids = [-1] * 68
    for o in empties:
        k = int(o["blendforge_landmark"])
        if 0 <= k < 68:  # parented to obj without an offset: its location is in obj's coordinates
            ids[k] = tree.find(to_yup(o.location))[1]
    return ids


def show_landmarks(obj, src: Path) -> int:
    """Put the 68 landmarks of ``src`` (a landmarks.json) as empties under ``obj``."""
    if not src.exists():
        return 0
    ids = json.loads(src.read_text())["vertices"]
    coll = bpy.data.collections.get(LANDMARKS) or bpy.data.collections.new(LANDMARKS)
    if coll.name not in bpy.context.scene.collection.children:
        bpy.context.scene.collection.children.link(coll)
    for o in list(coll.objects):
        if o.parent == obj:
            bpy.data.objects.remove(o)
    basis = obj.data.shape_keys.key_blocks[0].data if obj.data.shape_keys else obj.data.vertices
    size = max(obj.dimensions) / 150 if max(obj.dimensions) > 0 else 0.002
    n = 0
    for k, i in enumerate(ids):
        if i < 0:
            continue
        e = bpy.data.objects.new(f"lm_{k:02d}", None)
        e.empty_display_type = "SPHERE"
        e.empty_display_size = size
        e["blendforge_landmark"] = k
        e.parent = obj
        e.location = basis[i].co
        coll.objects.link(e)
        n += 1
    return n


# ---- the job -------------------------------------------------------------------------------------

def job_command(props, folder: Path, out: Path, overrides: list[str] | None = None) -> list[str]:
    inst = _installation()
    if not inst["python"] or not Path(inst["python"]).exists() or not Path(inst["run_py"]).exists():
        raise RuntimeError("blendforge is not found: build this add-on with `blendforge blender-addon --zip FILE` "
                           "from blendforge's environment, or set BLENDFORGE_PYTHON and BLENDFORGE_RUN_PY")
    cmd = [inst["python"], inst["run_py"], f"target.path={folder}", f"output_dir={out}",
           f"backend={props.backend}", "tracking=none"]
    if props.source_path.strip():
        cmd.append(f"source.path={bpy.path.abspath(props.source_path.strip())}")
    return cmd + list(overrides or [])


def finish(obj, out: Path, folder: Path) -> tuple[list[str], int]:
    """The run's shapes as shape keys, and the landmarks it used (detected, else the mesh's own)."""
    names = apply_shapes(obj, out)
    detected = out / "landmarks" / "target_landmarks.json"
    return names, show_landmarks(obj, detected if detected.exists() else folder / "landmarks.json")


def run_blocking(obj, props, overrides: list[str] | None = None, work: Path | None = None) -> dict:
    """Export, run the job to the end, apply: what the headless command and tests use."""
    work = Path(work or tempfile.mkdtemp(prefix="blendforge-"))
    folder, out = work / "character", work / "run"
    exported = export_character(obj, folder)
    p = subprocess.run(job_command(props, folder, out, overrides), capture_output=True, text=True)
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(f"blendforge failed ({p.returncode}): {last}")
    names, n_lm = finish(obj, out, folder)
    return {"exported": exported, "shapes": names, "landmarks_shown": n_lm, "run_dir": str(out), "log": p.stdout}


class BlendforgeProps(bpy.types.PropertyGroup):
    source_path: bpy.props.StringProperty(
        name="Source", subtype="FILE_PATH", default="",
        description="A head with the 52 ARKit shapes (.glb, .npz, character folder); empty: the ICT FaceKit head that ships")
    backend: bpy.props.EnumProperty(name="Backend", items=BACKENDS, default="blend")
    progress: bpy.props.FloatProperty(default=0.0, min=0.0, max=1.0)
    status: bpy.props.StringProperty(default="")
    running: bpy.props.BoolProperty(default=False)


class BLENDFORGE_OT_generate(bpy.types.Operator):
    """Generate the 52 ARKit shape keys of the active mesh (blendforge runs in the background)"""
    bl_idname = "blendforge.generate"
    bl_label = "Generate ARKit shape keys"
    bl_options = {"REGISTER", "UNDO"}

    _timer = None
    _proc = None

    @classmethod
    def poll(cls, context):
        o = context.active_object
        return o is not None and o.type == "MESH" and not context.scene.blendforge.running

    def execute(self, context):
        obj, props = context.active_object, context.scene.blendforge
        if bpy.app.background:  # no event loop: run to the end
            try:
                res = run_blocking(obj, props)
            except RuntimeError as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            self.report({"INFO"}, f"{len(res['shapes'])} ARKit shape keys on {obj.name}")
            return {"FINISHED"}
        work = Path(tempfile.mkdtemp(prefix="blendforge-"))
        self.obj_name, self.folder, self.out = obj.name, work / "character", work / "run"
        try:
            export_character(obj, self.folder)
            cmd = job_command(props, self.folder, self.out)
        except RuntimeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.log = open(work / "log.txt", "w+")
        self._proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, text=True)
        self.milestones = [(m.format(backend=props.backend), f) for m, f in MILESTONES]
        self.started = time.time()
        props.running, props.progress, props.status = True, 0.02, "starting blendforge"
        self._timer = context.window_manager.event_timer_add(0.5, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._proc.terminate()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        props = context.scene.blendforge
        self.log.seek(0)
        for line in self.log.read().splitlines():
            for m, f in self.milestones:
                if line.startswith(m):
                    props.progress = max(props.progress, f)
        props.status = f"running {props.backend} ({time.time() - self.started:.0f} s; Esc stops)"
        for area in context.screen.areas:
            area.tag_redraw()
        code = self._proc.poll()
        if code is None:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        props.running = False
        if code != 0:
            self.log.seek(0)
            lines = [l for l in self.log.read().splitlines() if l.strip()]
            props.status, props.progress = f"failed: {lines[-1] if lines else code}", 0.0
            self.report({"ERROR"}, props.status)
            return {"CANCELLED"}
        obj = bpy.data.objects[self.obj_name]
        names, n_lm = finish(obj, self.out, self.folder)
        props.status, props.progress = f"{len(names)} ARKit shape keys; {n_lm} landmarks shown", 1.0
        self.report({"INFO"}, props.status)
        return {"FINISHED"}


class BLENDFORGE_PT_panel(bpy.types.Panel):
    bl_label = "blendforge ARKit"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "blendforge"

    def draw(self, context):
        props, lay = context.scene.blendforge, self.layout
        o = context.active_object
        if o is None or o.type != "MESH":
            lay.label(text="Select the head mesh")
            return
        keys = o.data.shape_keys
        lay.label(text=f"{o.name}: {len(o.data.vertices)} vertices, {len(keys.key_blocks) - 1 if keys else 0} shape keys")
        lay.prop(props, "source_path")
        lay.prop(props, "backend")
        lay.operator(BLENDFORGE_OT_generate.bl_idname, icon="SHAPEKEY_DATA")
        if props.running or props.status:
            if hasattr(lay, "progress"):
                lay.progress(factor=props.progress, type="BAR", text=props.status)
            else:
                lay.label(text=f"{props.progress:.0%} {props.status}")


CLASSES = (BlendforgeProps, BLENDFORGE_OT_generate, BLENDFORGE_PT_panel)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.blendforge = bpy.props.PointerProperty(type=BlendforgeProps)


def unregister():
    del bpy.types.Scene.blendforge
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
