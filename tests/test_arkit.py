import pytest

from framework import arkit


def test_52_unique_names_and_mirrors():
    assert len(arkit.ARKIT_NAMES) == 52 == len(set(arkit.ARKIT_NAMES))
    assert len(arkit.MIRROR_PAIRS) == 20
    for a, b in arkit.MIRROR_PAIRS:
        assert arkit.MIRROR[a] == b and arkit.MIRROR[b] == a
    assert arkit.MIRROR["jawOpen"] == "jawOpen"
    assert set(arkit.SEED_EVAL_20) <= arkit.ARKIT_SET and len(set(arkit.SEED_EVAL_20)) == 20
    assert set(arkit.SEED_FIGURE_7) <= arkit.ARKIT_SET and len(set(arkit.SEED_FIGURE_7)) == 7


@pytest.mark.parametrize("raw", ["eyeBlink_L", "EyeBlinkLeft", "eye_blink_left",
                                 "blendShape2.eyeBlink_L", "eyeBlinkLeft", "eyeBlink_L.obj",
                                 "Face:eyeBlinkLeft", "EYEBLINK_LEFT"])
def test_aliases(raw):
    assert arkit.normalize_name(raw) == "eyeBlinkLeft"


@pytest.mark.parametrize("raw,expected", [("mouthRollLower", "mouthRollLower"),
                                          ("jawForward", "jawForward"), ("MouthLeft", "mouthLeft"),
                                          ("mouthShrugUpper", "mouthShrugUpper"),
                                          ("TongueOut", "tongueOut"), ("nose_sneer_r", "noseSneerRight"),
                                          ("ctrl_07", None), ("smile", None),
                                          # a capital side closing a camelCase word is a side
                                          ("eyeBlinkL", "eyeBlinkLeft"), ("cheekSquintR", "cheekSquintRight"),
                                          ("EyeLookInL", "eyeLookInLeft"), ("jawL", "jawLeft"),
                                          # ... a word's own last letter or a capital after a capital is not
                                          ("mouthRollUppeR", None), ("EYEBLINKL", None), ("smileL", None)])
def test_names_that_end_like_sides(raw, expected):
    assert arkit.normalize_name(raw) == expected


@pytest.mark.parametrize("raw,expected", [
    ("Blink", "both"), ("Fcl_EYE_Close", "both"), ("EyeClose", "both"), ("eyes_closed", "both"), ("まばたき", "both"),
    ("Blink_L", "Left"), ("blinkLeft", "Left"), ("Fcl_EYE_Close_L", "Left"), ("Blink_Left_Eye", "Left"),
    ("Fcl_EYE_Close_R", "Right"), ("blink_right", "Right"), ("Wink_R", "Right"),
    ("Blink.L", "Left"), ("EyeClose.R", "Right"), ("Head.Blink.L", "Left"), ("vrc.blink_right", "Right"),
    ("eCTRLEyesClosed", "both"), ("eCTRLEyesClosedL", "Left"), ("eCTRLEyesClosedR", "Right"),
    ("eCTRLMouthSmile", None), ("Smile.L", None), ("vrc.lowerlid_left", None), ("Blink.X", None),
    ("Face.M_F00_000_00_Fcl_EYE_Close", "both"), ("Face.M_F00_000_00_Fcl_EYE_Close_L", "Left"),
    ("M_M00_000_00_Fcl_EYE_Close_R", "Right"), ("Face.M_F00_000_00_Fcl_EYE_Joy_L", None),
    ("Face.M_F00_000_00_Fcl_MTH_A", None),
    ("ウィンク２", "Left"), ("ｳｨﾝｸ２右", "Right"), ("ウィンク２右", "Right"), ("ｳｨﾝｸ2", "Left"), (" ウィンク２ ", "Left"),
    ("ウィンク", None), ("ウィンク右", None), ("ｳｨﾝｸ", None), ("笑い", None),   # MMD's smiling winks are not plain closes
    # not plain blinks: an emotion that also closes the eyes, a wink without its side, other shapes
    ("Fcl_EYE_Joy", None), ("Fcl_EYE_Joy_L", None), ("Blink_Happy", None), ("Wink", None),
    ("Close_Mouth", None), ("Fcl_ALL_Joy", None), ("vrc.v_aa", None), ("Fcl_EYE_Surprised", None),
    ("Blink_L_R", None), ("eye", None)])
def test_blink_controllers_by_name(raw, expected):
    assert arkit.blink_controller(raw) == expected


def test_every_arkit_name_roundtrips_through_live_link_spelling():
    for n in arkit.ARKIT_NAMES:
        assert arkit.normalize_name(n[0].upper() + n[1:]) == n
        assert arkit.normalize_name(n) == n


def test_ict_split_shapes_are_summed():
    assert arkit.normalize_name("browInnerUp_L") == "browInnerUpLeft"
    merged = arkit.merge_split({"browInnerUpLeft": 1.0, "browInnerUpRight": 2.0, "cheekPuffLeft": 3.0,
                                "cheekPuffRight": 4.0, "jawOpen": 5.0})
    assert merged == {"browInnerUp": 3.0, "cheekPuff": 7.0, "jawOpen": 5.0}


def test_duplicate_meaning_is_an_error():
    with pytest.raises(ValueError, match="both mean 'eyeBlinkLeft'"):
        arkit.normalize_names(["eyeBlink_L", "EyeBlinkLeft"], "x")


def test_character_creators_numbered_arkit_morphs_are_the_shapes_beside_its_own():
    """CC4 numbers its ARKit morphs (A14_Eye_Blink_Left) and keeps its own beside them (Eye_Blink_L,
    Mouth_Smile_L), which loose aliases read as the same shapes: the numbered ones are the ARKit
    shapes, the others rig controllers, said so; Blender's side after a dot is a side."""
    assert arkit.normalize_name("A14_Eye_Blink_Left") == "eyeBlinkLeft"
    assert arkit.normalize_name("A01_Brow_Inner_Up") == "browInnerUp"
    assert arkit.normalize_name("A52_Tongue_Out") == "tongueOut"
    assert arkit.normalize_name("eyeBlink.L") == "eyeBlinkLeft" and arkit.normalize_name("mouthSmile.R") == "mouthSmileRight"
    assert arkit.normalize_name("blendShape1.jawOpen") == "jawOpen" and arkit.normalize_name("A99_Smirk") is None
    with pytest.warns(UserWarning, match="another name spells more exactly .* Eye_Blink_L .A14_Eye_Blink_Left is eyeBlinkLeft."):
        out = arkit.normalize_names(["Eye_Blink_L", "A14_Eye_Blink_Left", "A38_Mouth_Smile_Left", "Mouth_Smile_L",
                                     "V_Open"], "x")
    assert out == {"A14_Eye_Blink_Left": "eyeBlinkLeft", "A38_Mouth_Smile_Left": "mouthSmileLeft"}
    for pair in (["A25_Jaw_Open", "jawOpen"], ["A25_Jaw_Open", "A26_Jaw_Open"]):   # as exact, or both numbered
        with pytest.raises(ValueError, match="both mean 'jawOpen'"):
            arkit.normalize_names(pair, "x")


def test_an_arkit_name_after_a_prefix_of_its_own_is_that_shape_unless_spelled_without_it():
    """Exporters and asset stores prefix ARKit's names (ARKit_eyeBlinkLeft, facs_bs_EyeBlinkLeft):
    an exact ARKit spelling after a separator is that shape, said so; beside the name without a
    prefix it is a rig controller; a prefix that names a shape itself (a corrective of two) is none."""
    f = arkit.normalize_name
    assert [f(n) for n in ("ARKit_eyeBlinkLeft", "facs_bs_EyeBlinkLeft", "BS-jawOpen", "head_tongueOut",
                           "Body.ARKit_mouthSmileLeft", "CTRL_expressions_eyeBlinkL", "BS_JawR")] == [
        "eyeBlinkLeft", "eyeBlinkLeft", "jawOpen", "tongueOut", "mouthSmileLeft", "eyeBlinkLeft", "jawRight"]
    assert [f(n) for n in ("jawOpen_mouthClose", "ARKit_eyeblinkleft", "ARKitjawOpen", "Fcl_MTH_A",
                           "vrc.v_aa", "BS_jawOpenL", "BS_eyeBlinkl", "eyeBlinkL_eyeSquintL")] == [None] * 8
    with pytest.warns(UserWarning, match="read as ARKit shapes after a prefix of their own: ARKit_jawOpen as jawOpen"):
        assert arkit.normalize_names(["ARKit_jawOpen", "smile"], "x") == {"ARKit_jawOpen": "jawOpen"}
    for names in (["ARKit_jawOpen", "jawOpen"], ["jawOpen", "ARKit_jawOpen"]):
        with pytest.warns(UserWarning, match=r"kept as rig controllers: ARKit_jawOpen \(jawOpen is jawOpen\)"):
            assert arkit.normalize_names(names, "x") == {"jawOpen": "jawOpen"}
    with pytest.raises(ValueError, match="both mean 'jawOpen'"):
        arkit.normalize_names(["A_jawOpen", "B_jawOpen"], "x")


def test_a_prefix_that_changes_the_motion_makes_a_rig_controller_not_the_arkit_shape():
    """``Half_jawOpen`` opens the jaw half way and ``Fix_jawOpen`` corrects it: read as jawOpen they
    would be kept as the artist's jawOpen, at the wrong size; they are rig controllers, while an
    exporter's namespace before the same name is still read as the shape."""
    f = arkit.normalize_name
    assert [f(n) for n in ("Half_jawOpen", "BS_Half_jawOpen", "HalfOpen_jawOpen", "50_jawOpen",
                           "Fix_jawOpen", "Big_mouthSmileLeft", "AntiEye_eyeBlinkLeft")] == [None] * 7
    assert [f(n) for n in ("Wolf3D_Head_jawOpen", "v2_jawOpen", "Max_jawOpen", "BodyPart_eyeBlinkL")] == [
        "jawOpen", "jawOpen", "jawOpen", "eyeBlinkLeft"]
    with pytest.warns(UserWarning, match="kept as rig controllers: Half_jawOpen"):
        assert arkit.normalize_names(["Half_jawOpen", "ARKit_eyeBlinkLeft"], "x") == {
            "ARKit_eyeBlinkLeft": "eyeBlinkLeft"}


def test_unknown_names_warn():
    with pytest.warns(UserWarning, match="not ARKit"):
        out = arkit.normalize_names(["jawOpen", "smirk"], "x")
    assert out == {"jawOpen": "jawOpen"}
