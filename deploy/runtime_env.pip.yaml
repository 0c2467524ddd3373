# runtime_env.yaml plus the project's dependencies installed per job (for nodes that only have
# Ray: a plain rayproject/ray:2.60.0-py311 image). Kept equal to pyproject.toml's dependencies
# but Ray and its OpenTelemetry exporter, which the node's own Ray install provides (the node's
# metrics agent exports the metrics; tests/test_deploy.py checks). The first job on a node builds the environment (minutes), later
# jobs reuse it.
#
#   ray job submit --address http://127.0.0.1:8265 --runtime-env deploy/runtime_env.pip.yaml -- python -m takead run ...
working_dir: .
excludes:
  - ".git"
  - ".venv"
  - "runs"
  - "results/videos"
  - "*.mcap"
  - "__pycache__"
pip:
  - "torch==2.13.0"
  - "highway-env==1.12.1"
  - "gymnasium>=1.0,<1.5"
  - "numpy>=1.26"
  - "mcap>=1.2"
  - "foxglove-sdk>=0.30"
  - "zstandard>=0.22"
  - "safetensors>=0.4"
  - "onnxruntime>=1.20"
  - "onnx>=1.17"
  - "rich>=13"
  - "pyyaml>=6"
  - "imageio>=2.30"
  - "matplotlib>=3.8"
  - "tensorboard>=2.15"
  - "psutil>=5.9"
  - "pyarrow>=15"
  - "protobuf>=4.25"
env_vars:
  PYTHONUNBUFFERED: "1"
