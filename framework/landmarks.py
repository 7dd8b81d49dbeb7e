"""The 68-point multi-PIE landmark scheme that ``landmarks.json`` uses: its groups and subsets."""
from __future__ import annotations

import numpy as np

from .errors import InputError

SCHEME = "multipie68"
N_LANDMARKS = 68

JAW = list(range(0, 17))
BROWS = list(range(17, 27))
NOSE = list(range(27, 36))
EYE_RIGHT = list(range(36, 42))   # the subject's right eye (image left)
EYE_LEFT = list(range(42, 48))
MOUTH = list(range(48, 68))
CHIN = [6, 7, 8, 9, 10]
#: the seed's 49 inner landmarks: without the jaw contour and the two inner mouth corners
INNER_49 = [i for i in range(N_LANDMARKS) if i >= 17 and i not in (60, 64)]
#: landmarks that expressions barely move (nose bridge and tip, eye corners): head pose comes from them
STABLE = [27, 28, 29, 30, 31, 35, 36, 39, 42, 45]
#: named subsets a user can pick (``landmarks=inner49``)
SUBSETS = {"all": list(range(N_LANDMARKS)), "inner49": INNER_49}


class LandmarkDetectionError(InputError):
    """Automatic landmarks failed on a character; the message says how to supply them."""


def subset(spec) -> list[int]:
    """Landmark indices of a named subset ("all", "inner49") or an explicit list of 0-based ids."""
    if isinstance(spec, str):
        if spec not in SUBSETS:
            raise ValueError(f"unknown landmark set '{spec}'; known: {', '.join(SUBSETS)} or a list of 0-based ids")
        return SUBSETS[spec]
    ids = [int(i) for i in spec]
    if any(i < 0 or i >= N_LANDMARKS for i in ids):
        raise ValueError(f"landmark ids must lie in 0..{N_LANDMARKS - 1}, got {ids}")
    return ids


# --- automatic landmarks -------------------------------------------------------------------------
#: MediaPipe FaceMesh point(s) for each of the 68 points (the mean where two are given). Jaw 0-16
#: runs from the subject's right ear to the left, as in multi-PIE; brows, nose, eyes, mouth follow.
MEDIAPIPE_TO_68: list[tuple[int, ...]] = [
    (127,), (234,), (93,), (132, 58), (58, 172), (136,), (150,), (176,), (152,),
    (400,), (379,), (365,), (397, 288), (361,), (323,), (454,), (356,),
    (70,), (63,), (105,), (66,), (107,), (336,), (296,), (334,), (293,), (300,),
    (168,), (197, 6), (5,), (4,), (75,), (97,), (2,), (326,), (305,),
    (33,), (160,), (158,), (133,), (153,), (144,), (362,), (385,), (387,), (263,), (373,), (380,),
    (61,), (39,), (37,), (0,), (267,), (269,), (291,), (405,), (314,), (17,), (84,), (181,),
    (78,), (82,), (13,), (312,), (308,), (317,), (14,), (87,),
]
#: the two outer eye corners: the unit of landmark errors
EYE_CORNERS = (36, 45)
#: points on the face's mid-line: chin, nose bridge and tip, lip centres (upper, lower, inner)
MIDLINE = (8, 27, 28, 29, 30, 33, 51, 57, 62, 66)
#: an eye point takes the front-most visible vertex within this many eye-corner distances of where
#: it was found, in the image (not one deep in a socket behind the lid margin)
LID_FRONT = 0.04
#: detected landmarks are refused when the nose tip (30) is less than this many eye-corner
#: distances in front of the outer eye corners
MIN_NOSE_RELIEF = 0.2

_HOW_TO_SUPPLY = ("Give the character a landmarks.json beside its neutral.obj: "
                  '{"scheme": "multipie68", "vertices": [68 vertex ids, -1 where unknown]} '
                  "(the 68-point multi-PIE order: jaw 0-16, brows 17-26, nose 27-35, eyes 36-47, mouth 48-67); "
                  "in Blender, select each vertex and read its index from the spreadsheet.")


def mediapipe_to_68(points: np.ndarray) -> np.ndarray:
    """(478, k) MediaPipe points -> (68, k) in the 68-point scheme."""
    P = np.asarray(points)
    return np.stack([P[list(ids)].mean(0) for ids in MEDIAPIPE_TO_68])


def landmark_errors(found: np.ndarray, truth: np.ndarray, vertices: np.ndarray,
                    truth_vertices: np.ndarray | None = None) -> np.ndarray:
    """Per-point distance between two landmark sets in units of the true outer-eye-corner distance.

    Args:
        found, truth: (68,) vertex ids (-1 unknown).
        vertices: (V, 3) positions for ``found``; ``truth_vertices`` for ``truth`` (default the same).

    Returns:
        (68,) distances, NaN where either is unknown.
    """
    Vt = vertices if truth_vertices is None else truth_vertices
    found, truth = np.asarray(found), np.asarray(truth)
    unit = float(np.linalg.norm(Vt[truth[EYE_CORNERS[0]]] - Vt[truth[EYE_CORNERS[1]]]))
    ok = (found >= 0) & (truth >= 0)
    d = np.full(len(found), np.nan)
    d[ok] = np.linalg.norm(vertices[found[ok]] - Vt[truth[ok]], axis=1) / unit
    return d


#: the openings a head mesh often has and the landmarks that lie on their rims: (name, the two
#: corners at the opening's -x and +x ends (the subject's right, then left, facing +Z with Y up), the
#: upper rim's points and the lower rim's, each with its place between the corners)
OPENINGS = (
    ("right eye", (36, 39), ((37, 1 / 3), (38, 2 / 3)), ((41, 1 / 3), (40, 2 / 3))),
    ("left eye", (42, 45), ((43, 1 / 3), (44, 2 / 3)), ((47, 1 / 3), (46, 2 / 3))),
    ("mouth", (60, 64), ((61, 0.25), (62, 0.5), (63, 0.75)), ((67, 0.25), (66, 0.5), (65, 0.75))),
)
#: a hole of the mesh is a feature's opening when it is part of the face's surface (the mesh piece
#: the nose tip is on), its centre lies within OPENING_NEAR of the feature's detected width of the
#: detected centre, it is 1 / OPENING_WIDTH to OPENING_WIDTH times as wide, and its depth (extent
#: along Z) is at most OPENING_DEPTH of its width (a rim, not the inside of a mouth bag)
OPENING_NEAR, OPENING_WIDTH, OPENING_DEPTH = 0.5, 2.0, 0.6


def _ring(opening) -> list[int]:
    """The landmarks of one of OPENINGS: its two corners, then its upper and lower rims' points."""
    _, corners, upper, lower = opening
    return list(corners) + [i for i, _ in upper + lower]


def _rim_loops(V: np.ndarray, triangles: np.ndarray, nose: int) -> list[np.ndarray]:
    """The mesh's holes that can be a feature's opening: on the nose tip's piece, shallow."""
    from scipy.sparse.csgraph import connected_components

    from .geometry.operators import boundary_loops, vertex_adjacency

    _, piece = connected_components(vertex_adjacency(triangles, len(V)), directed=False)
    return [lp for lp in boundary_loops(triangles)
            if len(lp) >= 8 and (piece[lp] == piece[nose]).all()
            and np.ptp(V[lp, 2]) <= OPENING_DEPTH * np.ptp(V[lp, 0])]


def find_openings(V: np.ndarray, triangles: np.ndarray, ids: np.ndarray,
                  openings=OPENINGS) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Feature name -> (upper rim, lower rim) for each feature of ``openings`` that has a hole
    where its landmarks ``ids`` lie (see OPENING_NEAR): each rim the hole's vertex ids from its -x
    end to its +x end (both ends included). ``V`` faces +Z with Y up."""
    V = np.asarray(V, np.float64)
    ids = np.asarray(ids)
    loops = _rim_loops(V, triangles, int(ids[30]))
    taken, found = set(), {}
    for opening in openings:
        name, ring = opening[0], _ring(opening)
        if (ids[ring] < 0).any():
            continue
        P = V[ids[ring], :2]
        centre, width = P.mean(0), abs(P[1, 0] - P[0, 0])
        if width <= 0:
            continue
        best = None
        for k, lp in enumerate(loops):
            xy = V[lp, :2]
            span = float(np.ptp(xy[:, 0]))
            dist = float(np.linalg.norm(xy.mean(0) - centre))
            if (k not in taken and dist < OPENING_NEAR * width
                    and width / OPENING_WIDTH < span < width * OPENING_WIDTH
                    and (best is None or dist < best[0])):
                best = (dist, k)
        if best is None:
            continue
        lp = loops[best[1]]
        x = V[lp, 0]
        a, b = int(np.argmin(x)), int(np.argmax(x))
        n = len(lp)
        arc1 = np.array([lp[(a + j) % n] for j in range((b - a) % n + 1)])      # -x end -> +x end one way round
        arc2 = np.array([lp[(a - j) % n] for j in range((a - b) % n + 1)])      # ... and the other way
        if len(arc1) < 3 or len(arc2) < 3:
            continue
        found[name] = (arc1, arc2) if V[arc1, 1].mean() > V[arc2, 1].mean() else (arc2, arc1)
        taken.add(best[1])
    return found


def rim_point(V: np.ndarray, rim: np.ndarray, t: float) -> int:
    """The vertex of ``rim`` (ids from its -x end to its +x end) nearest the place ``t`` (0-1) of
    the way between its ends along X."""
    x0, x1 = V[rim[0], 0], V[rim[-1], 0]
    inner = rim[1:-1]
    return int(inner[np.argmin(np.abs(V[inner, 0] - (x0 + t * (x1 - x0))))])


def snap_to_openings(V: np.ndarray, triangles: np.ndarray, ids: np.ndarray,
                     openings=OPENINGS) -> tuple[np.ndarray, list[str]]:
    """Eye and inner-lip landmarks moved onto the rims of the mesh's own openings.

    A head mesh often has a hole for each eye and the mouth (the eyeballs and teeth are other
    meshes). The lid and inner-lip points a detector finds on a render can sit far from those
    rims (on the ICT benchmark source the lower lids land near the upper ones, on a big-eyed
    target an upper lid point a fifth of the eye's width down inside the opening), and a
    registration through them maps the source's lids across the target's eye opening: every blink
    then misses. The rim is the feature's own edge:
    where a hole lies where a feature was detected and is about as wide (:func:`find_openings`),
    its -x and +x ends are the corners and the points of its upper and lower halves at the
    scheme's places between them (a third and two thirds for an eyelid, quarters for the inner
    lips) are the lid or lip points. Features with no such hole (a head whose eyes are closed
    surfaces) keep the detected points.

    Args:
        V: (V, 3) the neutral, facing +Z with Y up.
        triangles: (T, 3).
        ids: (68,) detected vertex ids.

    Returns:
        (68,) ids, and the names of the features moved onto an opening.
    """
    V = np.asarray(V, np.float64)
    out = np.asarray(ids).copy()
    found = find_openings(V, triangles, out, openings)
    for name, (lo, hi), upper, lower in openings:
        if name not in found:
            continue
        up, down = found[name]
        out[lo], out[hi] = up[0], up[-1]
        for rim, points in ((up, upper), (down, lower)):
            for i, t in points:
                out[i] = rim_point(V, rim, t)
    return out, [name for name, *_ in openings if name in found]


def unsnap(ids: np.ndarray, unsnapped: np.ndarray, features: list[str], openings=OPENINGS) -> np.ndarray:
    """``ids`` with the points of ``features`` (names in ``openings``) back where the detector
    put them (``unsnapped``): for a feature that only one of two characters has an opening for."""
    out = np.asarray(ids).copy()
    for opening in openings:
        if opening[0] in features:
            out[_ring(opening)] = np.asarray(unsnapped)[_ring(opening)]
    return out


def moving_vertices(character, share: float = 0.05, max_frames: int = 64) -> np.ndarray | None:
    """(V,) bool: the vertices the character's own shapes move (blendshapes, rig controllers, frames
    of its animation), more than ``share`` of the largest motion; None when nothing moves. On an
    avatar whose face is part of one body mesh (VRChat's "Body"), that is the face."""
    N = np.asarray(character.neutral, np.float64)
    shapes = list(character.blendshapes.values()) + list(character.rig.values())
    if character.animation is not None and len(character.animation):
        A = character.animation
        shapes += list(A[np.linspace(0, len(A) - 1, min(len(A), max_frames)).astype(int)])
    if not shapes:
        return None
    m = np.zeros(len(N))
    for S in shapes:
        m = np.maximum(m, np.linalg.norm(np.asarray(S, np.float64) - N, axis=1))
    top = float(m.max())
    return m > share * top if top > 0 else None


def _face_region_tries(V: np.ndarray, size: int, moving: np.ndarray | None) -> list:
    """Framings of the face when the whole mesh is more than a head (a body, an avatar): the box of
    what its shapes move, widened (the lids and lips they move lie inside the face), then the top
    of the mesh in slabs of a full-body figure's head (an eighth of its height), a chibi's (a
    fifth, a third)."""
    from .render import Camera

    out = []
    if moving is not None and moving.sum() >= 3:
        lo, hi = V[moving, :2].min(0), V[moving, :2].max(0)
        c, half = (lo + hi) / 2, float((hi - lo).max() / 2)
        for widen in (1.6, 2.4):
            out.append((f"part its shapes move (x{widen})", Camera(c, max(half * widen, 1e-9), size)))
    height = float(np.ptp(V[:, 1]))
    for part in (8, 5, 3):
        top = V[:, 1] > V[:, 1].max() - height / part
        if top.sum() >= 3:
            out.append((f"top {1 / part:.0%} of its height", Camera.fit(V, size, margin=1.15, region=top)))
    return out


def detect_landmarks(character, size: int = 512, landmarker=None, views: int = 5,
                     moving: np.ndarray | None = None):
    """The 68 landmark vertices of a character's neutral, found on renders by MediaPipe.

    Renders the neutral (the whole head, then ``views`` framings of the detected face),
    detects MediaPipe's 478 points (averaged over the framings), maps them to the 68-point
    scheme, casts each back onto the mesh and takes the nearest visible vertex.

    Args:
        character: a :class:`framework.character.Character` facing +Z, Y up.
        size: render size in pixels.
        landmarker: a :class:`framework.perception.FaceLandmarker` (one is made when None).
        views: framings of the face whose detections are averaged (1 to 5).
        moving: (V,) bool, the vertices the character's own shapes move (:func:`moving_vertices`):
            where the three usual renders find no face, the face is looked for there, then at the
            top of the mesh (a head that is part of a whole body).

    Returns:
        ((68,) int32 vertex ids, report dict: the render it used ("image", "camera", "render"),
        the 68 detected pixel positions, how many rays fell into holes, the nose relief, the features
        moved onto the rims of the mesh's openings ("openings") and the ids before that ("unsnapped")).

    Raises:
        LandmarkDetectionError: no face was found on any render, with how to supply landmarks.
    """
    from scipy.spatial import cKDTree

    from .perception import shared_model
    from .render import Camera, render_grey, unproject, visible_vertices

    det = landmarker or shared_model("landmarker")
    V, T = np.asarray(character.neutral, np.float64), character.triangles
    RV, RT = with_inner_meshes(character)  # rendered: the head with its eyes and teeth, not holes
    tries = [("whole mesh", Camera.fit(V, size))]
    top = V[:, 1] > np.quantile(V[:, 1], 0.35)   # a head with neck and shoulders: its upper part
    tries.append(("upper part", Camera.fit(V, size, region=top)))
    front = V[:, 2] > np.quantile(V[:, 2], 0.5)
    tries.append(("front half", Camera.fit(V, size, region=front & top)))
    tries += _face_region_tries(V, size, moving)        # rendered only where those find no face
    result, cam, how = None, None, None
    for how_, cam_ in tries:
        r = det(np.repeat(render_grey(RV, RT, cam_)[..., None], 3, -1))
        if r.found:
            result, cam, how = r, cam_, how_
            break
    if result is None:
        raise LandmarkDetectionError(
            character.source or character.name,
            f"automatic landmarks failed: MediaPipe found no face on {len(tries)} renders of the neutral "
            f"({', '.join(t[0] for t in tries)}); the face may be too stylized for the detector. " + _HOW_TO_SUPPLY)
    # then framed on the detected face (more pixels on it), from a few framings: MediaPipe's
    # points move a little with the framing, and the view is orthographic, so their mean in
    # mesh coordinates is steadier than any one of them
    lo, hi = np.nanmin(result.points[:, :2], 0), np.nanmax(result.points[:, :2], 0)
    centre = cam.unproject_xy(((lo + hi) / 2)[None])[0]
    half = float((hi - lo).max() / 2 * (2 * cam.half_extent / cam.size) * 1.3)
    framings = [(1.0, 0.0, 0.0), (1.15, 0.03, 0.02), (0.9, -0.03, 0.02), (1.08, 0.0, -0.04), (0.95, 0.02, -0.02)]
    xy, used = [], 0
    for scale, dx, dy in framings[:max(1, views)]:
        cam_v = Camera(centre + half * np.array([dx, dy]), half * scale, size)
        r = det(np.repeat(render_grey(RV, RT, cam_v)[..., None], 3, -1))
        if r.found:
            xy.append(cam_v.unproject_xy(mediapipe_to_68(r.points)[:, :2]))
            used += 1
    if not xy:   # the face framing lost it: keep the first detection
        xy = [cam.unproject_xy(mediapipe_to_68(result.points)[:, :2])]
    else:
        cam = Camera(centre, half, size)
    image = render_grey(RV, RT, cam)
    px = cam.project(np.concatenate([np.mean(xy, 0), np.zeros((N_LANDMARKS, 1))], 1))
    hits = unproject(RV, RT, cam, px)  # a hit on an eyeball takes the nearest visible head vertex (the lid)
    # a ray through a hole (an eye without an eyeball, an open mouth) can hit the inside of the
    # head far behind the face: such hits count as misses, and so do vertices that deep
    s = 2 * cam.half_extent / cam.size                 # mesh units per pixel
    eye = float(np.linalg.norm(px[EYE_CORNERS[0]] - px[EYE_CORNERS[1]])) * s
    ok = np.isfinite(hits[:, 2])
    z_face = float(np.median(hits[ok, 2])) if ok.any() else float(V[:, 2].max())
    ok &= hits[:, 2] > z_face - 0.6 * eye
    vis_mask = visible_vertices(V, T, cam) & (V[:, 2] > z_face - 0.6 * eye)
    vis = np.nonzero(vis_mask)[0]
    if len(vis) == 0:
        vis = np.arange(len(V))
    ids = np.empty(N_LANDMARKS, np.int32)
    if ok.any():
        ids[ok] = vis[cKDTree(V[vis]).query(hits[ok])[1]]
    proj = cam.project(V[vis])                         # the visible vertices in the image
    if (~ok).any():  # the ray fell into a hole (an eye without an eyeball, an open mouth)
        ids[~ok] = vis[cKDTree(proj).query(px[~ok])[1]]
    # an eye point's ray can pass the lid margin and hit the inside of a socket the mesh closes
    # (MakeHuman's lids roll into it: those hits lay 0.3 eye-corner distances behind its stored
    # points); the lid is the front-most visible vertex right under the point
    for i in EYE_RIGHT + EYE_LEFT:
        near = np.nonzero(np.linalg.norm(proj - px[i, :2], axis=1) < LID_FRONT * eye / s)[0]
        if len(near):
            ids[i] = vis[near[np.argmax(V[vis[near], 2])]]
    unsnapped = ids.copy()
    ids, openings = snap_to_openings(V, T, ids)
    # MediaPipe can "find" a face on a ball: a head's nose tip stands well in front of its eye
    # corners (0.35-0.70 eye-corner distances on the faces measured; 0.11 on a sphere)
    eye3 = float(np.linalg.norm(V[ids[EYE_CORNERS[0]]] - V[ids[EYE_CORNERS[1]]]))
    relief = float((V[ids[30], 2] - V[ids[list(EYE_CORNERS)], 2].mean()) / max(eye3, 1e-12))
    if relief < MIN_NOSE_RELIEF:
        raise LandmarkDetectionError(
            character.source or character.name,
            f"automatic landmarks rejected: MediaPipe reported a face, but on the mesh the nose tip stands only "
            f"{relief:.2f} eye-corner distances in front of the eye corners (a head: 0.35-0.70; required "
            f"{MIN_NOSE_RELIEF}), so the points do not sit on a face. " + _HOW_TO_SUPPLY)
    report = {"nose_relief": relief, "render": how + (f" then {used} face framings" if used else ""), "image": image, "points_px": px,
              "camera": cam, "rays_missed": int((~ok).sum()), "openings": openings,
              "unsnapped": unsnapped}
    return ids, report


def detect_landmarks_any_facing(character, **kwargs):
    """:func:`detect_landmarks` on the character as it faces, else turned to each of the other
    :data:`framework.orientation.FACINGS` in turn (a VRM 0.x avatar faces -Z, a Z-up export -Y).

    Returns:
        (ids, report, turn): the landmarks and report of the character turned by ``turn`` (the
        quarter turn (3, 3) that makes it face +Z with Y up; None: it already does).

    Raises:
        LandmarkDetectionError: no face in any facing (the message of the usual facing's try,
        and the facings looked at).
    """
    from .orientation import FACINGS, describe, facing_turn, turn_character
    from .seams import weld

    moving = moving_vertices(character)
    bare = character.replace(blendshapes={}, rig={}, animation=None)   # only the neutral and its meshes are rendered
    # seams welded: a cut surface shades each piece on its own (normals per piece), and the detector
    # saw the cuts (a cut demo target's landmarks moved, its shapes by up to 4% of the largest motion)
    bare, seam = weld(bare)
    if seam is not None and moving is not None:
        moving = seam.take(np.repeat(moving[:, None], 3, 1))[:, 0]
    kwargs.setdefault("moving", moving)
    first = None
    for R in FACINGS:
        R = None if np.array_equal(R, np.eye(3)) else R
        turned = turn_character(bare, R)
        try:
            ids, rep = detect_landmarks(turned, **kwargs)
        except LandmarkDetectionError as e:
            first = first or e
            continue
        more = facing_turn(turned.neutral, ids)     # the face found is tilted by another quarter turn
        if more is not None:
            R = more if R is None else more @ R
            ids, rep = detect_landmarks(turn_character(bare, R), **kwargs)
        if R is not None:
            rep["facing"] = describe(R)
        if seam is not None:
            ids, rep["unsnapped"] = seam.vertex_ids(ids), seam.vertex_ids(rep["unsnapped"])
        return ids, rep, R
    raise LandmarkDetectionError(first.path, f"{first.problem} Looked for the face with the head turned "
                                 f"every way exporters write it ({'; '.join(describe(R) for R in FACINGS)}).")


def with_inner_meshes(character) -> tuple[np.ndarray, np.ndarray]:
    """The head's vertices and triangles with those of its file's other meshes that lie inside
    the head's box (eyes, teeth, lashes; not hair or a body around it): what a face looks like."""
    V, T = np.asarray(character.neutral, np.float64), np.asarray(character.triangles, np.int64)
    lo, hi = V.min(0), V.max(0)
    pad = 0.02 * (hi - lo)
    Vs, Ts, n = [V], [T], len(V)
    for m in getattr(character, "meshes", None) or []:
        P = np.asarray(m.neutral, np.float64)
        if len(P) and (P.min(0) >= lo - pad).all() and (P.max(0) <= hi + pad).all():
            Vs.append(P)
            Ts.append(np.asarray(m.triangles, np.int64) + n)
            n += len(P)
    return np.concatenate(Vs), np.concatenate(Ts)


def landmark_picture(character, landmarks: np.ndarray, report: dict | None = None, size: int = 512):
    """The neutral with its 68 landmarks drawn and numbered (PIL image), for a person to check."""
    from PIL import Image, ImageDraw

    from .render import Camera, render_grey

    cam = (report or {}).get("camera") or Camera.fit_face(character.neutral, landmarks, size)
    img = (report or {}).get("image")
    if img is None:
        img = render_grey(character.neutral, character.triangles, cam)
    im = Image.fromarray(img).convert("RGB")
    d = ImageDraw.Draw(im)
    ok = np.asarray(landmarks) >= 0
    px = cam.project(character.neutral[np.asarray(landmarks)[ok]])
    for k, (x, y) in zip(np.nonzero(ok)[0], px):
        d.ellipse([x - 2.5, y - 2.5, x + 2.5, y + 2.5], fill=(220, 30, 30))
        d.text((x + 3, y - 4), str(k), fill=(30, 30, 160))
    if report is not None and "points_px" in report:
        for x, y in report["points_px"]:
            d.point((x, y), fill=(0, 160, 0))
    return im
