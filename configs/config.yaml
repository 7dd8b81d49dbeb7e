# Compositions only: every plugin's defaults live in its __init__ signature (framework/registry.py
# generates each plugin's config from it). Choose plugins by name: backend=wrap, extractor=pca ...
defaults:
  - backend: blend              # blend (most accurate on the benchmark) | rig_regions | latent | hybrid | deformation_transfer | wrap | rig_dictionary | third-party names
                                # (run.py: choosing extractor=, converter=, miner=, features= or experiment=paper without backend= means backend=latent)
  - features: dr                # parts of backend=latent (ignored by the classical backends)
  - extractor: vae
  - converter: mlp
  - miner: landmark
  - tracking: mlflow            # mlflow | none
  - _self_
  - experiment: fast            # fast (CPU minutes) | paper (the seed's numbers)
  # per-experiment training budgets of the chosen plugins (configs/budget/<kind>/<experiment>_<name>.yaml)
  - optional budget/backend@backend: ${experiment}_${backend}
  - optional budget/extractor@extractor: ${experiment}_${extractor}
  - optional budget/converter@converter: ${experiment}_${converter}
  - optional budget/miner@miner: ${experiment}_${miner}
  - override hydra/job_logging: stdout

source:
  path: null          # a character: folder (neutral.obj ...), FaceXModel/, .glb/.gltf or .npz; null = embedded ICT demo source
target:
  path: null          # null = embedded stylized demo target
  groundtruth: null   # folder of <arkitName>.obj, or a character with blendshapes: turns on scoring
  parts: null         # {mesh or piece name: skin | jaw | eye | bound | static | untouched}: overrides the parts found (metrics.json 'parts' names them)
parts: auto          # auto: teeth, eyes, lashes ... (pieces of the mesh, other meshes of a glTF) move by their kind | off: the backend moves the whole mesh
symmetry: auto       # auto: a mirror-symmetric target gets mirror-consistent shapes (each Left/Right pair the other's mirror image) | off
head_motion: auto    # auto: an animation whose frames move the whole head (a capture, a vertex cache) has that turn and shift taken out for the work | keep
glitches: drop       # drop: an animation's few frames that move a vertex farther than any expression (1.5 x the eye corners' distance: a vertex cache's broken frame) are left out for the work | keep
eye_degrees: 30.0    # eyeLook* at weight 1 where the source's eyes do not turn
landmarks: auto      # auto: if a character has no landmarks.json, both get MediaPipe's (on renders) | fill: only the missing | off
cache_dir: null      # renders, face-model outputs and fitted latent spaces by content hash (null = $BLENDFORGE_CACHE or ~/.cache/blendforge; off = none)
expressions: null    # emotions | folder of source-pose OBJs | .obj | .json of ARKit weight mixes: also transfer these
viewer: false        # true: serve the preview page of the run on 127.0.0.1 when it is done
viewer_port: 8765
output_dir: outputs/${backend._name_}
seed: null           # an int: the seed of every chosen plugin that samples or trains (backend.seed, extractor.seed, ...);
                     # null = each plugin's own (0). metrics.json 'seeded' lists the ones it reached (none: nothing in the run is random)
objective: null      # e.g. all.rel_mean: a job returns this summary number instead of its metrics (hydra/sweeper=optuna minimises it; needs target.groundtruth)
debug: false         # true: a bad input shows the full traceback (as HYDRA_FULL_ERROR=1 does)
device: null        # cpu | cuda: sets the device of every chosen plugin that trains (null = each plugin's own)

hydra:
  output_subdir: null
  run:
    dir: .
  sweep:
    dir: ${output_dir}
    subdir: .
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [output_dir, source.path, target.path, target.groundtruth, tracking, tracking.uri]
  callbacks:
    sweep_summary:
      _target_: framework.sweep.SweepSummary
