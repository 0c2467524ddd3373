# The runtime environment of `ray job submit` (and of the RayJob): the job ships this checkout's
# code (working_dir, uploaded from the directory you submit from: the repository root) on top of
# the packages the nodes already have (deploy/Dockerfile, or cluster.yaml's setup_commands).
#
#   ray job submit --address http://127.0.0.1:8265 --runtime-env deploy/runtime_env.yaml \
#       --entrypoint-resources '{"learner": 1}' -- takead run --preset smoke --out runs/smoke
#
# Nodes without the dependencies: use runtime_env.pip.yaml (installs them per job; slower start).
working_dir: .
excludes:
  - .git
  - .venv
  - runs
  - results/videos
  - "*.mcap"
  - __pycache__
env_vars:
  PYTHONUNBUFFERED: "1"
