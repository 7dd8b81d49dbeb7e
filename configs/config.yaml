# Compositions only: every plugin's defaults live in its __init__ signature (see framework/registry.py).
defaults:
  - backend: deformation_transfer
  - tracking: mlflow
  - _self_
  - override hydra/job_logging: stdout

source:
  path: null          # a character: folder (neutral.obj ...), FaceXModel/, .glb/.gltf or .npz; null = embedded ICT demo source
target:
  path: null          # null = embedded stylized demo target
  groundtruth: null   # folder of <arkitName>.obj, or a character with blendshapes: turns on scoring
output_dir: outputs/${backend._name_}
seed: 0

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
      _target_: framework.pipeline.SweepSummary
