"""File formats: OBJ, glTF/GLB, character folders, ICT FaceKit, .npz."""
from .character_io import (atomic_folder, load_character, load_shapes, read_landmarks,
                           save_character_folder, save_character_npz, write_character_glb,
                           write_landmarks)
from .gltf import read_gltf, write_glb
from .obj import read_obj, write_obj, write_objs

__all__ = ["atomic_folder", "load_character", "load_shapes", "read_landmarks",
           "save_character_folder", "save_character_npz", "write_character_glb",
           "write_landmarks", "read_gltf", "write_glb", "read_obj", "write_obj", "write_objs"]
