_name_: mlflow
uri: sqlite:///mlruns.db          # any MLflow tracking URI: postgresql://..., http://host:5000
experiment: blendforge
artifact_location: mlartifacts
