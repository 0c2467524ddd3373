# TakeAD on a Ray cluster, with Ray's cluster launcher (AWS here; change `provider` and the
# `node_config`s for GCP/Azure). Validated against ray/autoscaler/ray-schema.json by the tests.
#
#   ray get-auth-token --generate                 # once: the token every node and client shares
#   ray up deploy/cluster.yaml                    # head + 1 learner (GPU) node; rollout nodes autoscale
#   ray dashboard deploy/cluster.yaml             # SSH tunnel: dashboard + job API on localhost:8265
#   RAY_AUTH_MODE=token ray job submit --address http://127.0.0.1:8265 \
#       --runtime-env deploy/runtime_env.yaml --entrypoint-resources '{"learner": 1}' -- \
#       takead run --preset default --actors 16 --out /home/ray/runs/default --auto-resume \
#       --set rollout.resource=rollout
#
# Node types:
#   head     one GPU node: Ray's control plane (GCS, dashboard, job API, autoscaler) and the job's
#            driver (it asks for the `learner` resource), with the replay store, the learner and the
#            run directory (its disk is the store's; `ray rsync-down` copies it out). 4 of its 8
#            CPUs are offered to Ray (the learner, evaluation workers); the rest stay for the
#            control plane.
#   rollout  CPU nodes for rollout actors, 0..16, scaled by the autoscaler: each rollout actor asks
#            for 1 CPU + 1 `rollout`, and `takead scale --actors N` requests exactly N of those.
#
# Safe defaults: the dashboard and job API listen on 127.0.0.1 (reach them through
# `ray dashboard`, an SSH tunnel); token authentication is on (RAY_AUTH_MODE=token on every node
# and client; the token is copied from your ~/.ray/auth_token). Never open port 8265 (or 6379,
# 10001) to the internet: a job submission runs arbitrary code.
cluster_name: takead

max_workers: 16
upscaling_speed: 1.0
idle_timeout_minutes: 5

provider:
  type: aws
  region: us-west-2
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

# Every node runs Ray's own image (Python 3.11, Ray 2.60) in Docker; the GPU head its GPU build.
docker:
  head_image: rayproject/ray:2.60.0-py311-gpu
  worker_image: rayproject/ray:2.60.0-py311-cpu
  container_name: ray_container
  pull_before_run: true
  run_options:
    - --ulimit nofile=65536:65536

available_node_types:
  head:
    node_config:
      InstanceType: g5.2xlarge  # 1 x A10G, 8 vCPU: Ray's control plane, the driver, store and learner
      ImageId: latest_dlami  # Ray resolves the region's latest Deep Learning AMI (Docker + NVIDIA runtime)
    resources: {"CPU": 4, "GPU": 1, "learner": 1}
    min_workers: 0
    max_workers: 0
  rollout:
    node_config:
      InstanceType: c6i.4xlarge  # 16 vCPU: 16 rollout actors
      ImageId: latest_dlami
    resources: {"CPU": 16, "rollout": 16}
    min_workers: 0
    max_workers: 16

head_node_type: head

file_mounts:
  "~/takead": "."
  "~/.ray/auth_token": "~/.ray/auth_token"

rsync_exclude:
  - "**/.git"
  - "**/.venv"
  - "**/runs"
  - "**/__pycache__"

setup_commands:
  - pip install -q -c ~/takead/deploy/constraints.txt -e ~/takead
  - grep -q RAY_AUTH_MODE ~/.bashrc || echo 'export RAY_AUTH_MODE=token' >> ~/.bashrc

head_start_ray_commands:
  - ray stop
  - >-
    RAY_AUTH_MODE=token ray start --head --port=6379 --dashboard-host=127.0.0.1
    --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats

worker_start_ray_commands:
  - ray stop
  - RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
