# An MLflow tracking server (e.g. `mlflow server --host 0.0.0.0 --port 5000`).
defaults:
  - local
  - _self_
uri: http://127.0.0.1:5000
