# MLflow in a local directory: <store_dir>/mlflow.db (SQLite) and <store_dir>/artifacts.
# Browse it with: mlflow ui --backend-store-uri sqlite:///qlambda-runs/mlflow.db
uri: null                 # null: sqlite:///<abs store_dir>/mlflow.db; or http://host:5000 (a tracking server)
store_dir: qlambda-runs   # relative to the cwd; also holds the result spool
experiment: qlambda
curve_every: 50000        # env steps between logged curve points (5M steps: 100 points); null: every block
timeout_s: 10             # how long to wait for the tracking store to answer at start
retry_timeout_s: 120      # a failing write is retried with backoff this long before the sweep gives up
