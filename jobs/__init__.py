"""The edges of qlambda: Hydra configs, Ray execution and MLflow tracking around the pure core."""
