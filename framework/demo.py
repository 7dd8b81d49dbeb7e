"""The demo pair that ships in the package (ICT FaceKit source, a stylized target, its truth)."""
from importlib.resources import files

DATA = files("framework") / "data"
DEMO_SOURCE = DATA / "demo_source_ict.npz"
DEMO_TARGET = DATA / "demo_target_stylized.npz"
DEMO_GROUNDTRUTH = DATA / "demo_target_groundtruth.npz"
