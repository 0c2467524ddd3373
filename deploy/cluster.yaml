# TakeAD on a Ray cluster, with Ray's cluster launcher (AWS here; change `provider` and the
# `node_config`s for GCP/Azure). Validated against ray/autoscaler/ray-schema.json by the tests.
#
#   ray get-auth-token --generate                 # once: the token every node and client shares
#   ray up deploy/cluster.yaml                    # head + 1 learner (GPU) node; rollout nodes autoscale
#   ray dashboard deploy/cluster.yaml             # SSH tunnel: dashboard + job API on localhost:8265
#   RAY_AUTH_MODE=token ray job submit --address http://127.0.0.1:8265 \
#       --runtime-env deploy/runtime_env.yaml --entrypoint-resources '{"learner": 1}' -- \
#       takead run --preset default --actors 16 --out /home/ubuntu/runs/default --auto-resume \
#       --set rollout.resource=rollout
#
# Node types:
#   head     runs Ray's control plane only (num-cpus 0): GCS, dashboard, job API, autoscaler.
#   learner  one GPU node, always up (min = max = 1): the job's driver runs here (it asks for the
#            `learner` resource), and with it the replay store, the learner and the run directory
#            (its disk is the store's). Keeping it up keeps the run directory for --resume.
#   rollout  CPU nodes for rollout actors, 0..16, scaled by the autoscaler: each rollout actor asks
#            for 1 CPU + 1 `rollout`, and `takead scale --actors N` requests exactly N of those.
#
# Safe defaults: the dashboard and job API listen on 127.0.0.1 (reach them through
# `ray dashboard`, an SSH tunnel); token authentication is on (RAY_AUTH_MODE=token on every node
# and client; the token is copied from your ~/.ray/auth_token). Never open port 8265 (or 6379,
# 10001) to the internet: a job submission runs arbitrary code.
cluster_name: takead

max_workers: 17
upscaling_speed: 1.0
idle_timeout_minutes: 5

provider:
  type: aws
  region: us-west-2
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    node_config:
      InstanceType: m6i.xlarge
      ImageId: ami-0a0e4ef95325270c9  # an Ubuntu 22.04 AMI with Python 3.11 (use your region's)
    resources: {"CPU": 0}
    min_workers: 0
    max_workers: 0
  learner:
    node_config:
      InstanceType: g5.2xlarge  # 1 x A10G, 8 vCPU
      ImageId: ami-0a0e4ef95325270c9
    resources: {"CPU": 8, "GPU": 1, "learner": 1}
    min_workers: 1
    max_workers: 1
  rollout:
    node_config:
      InstanceType: c6i.4xlarge  # 16 vCPU: 16 rollout actors
      ImageId: ami-0a0e4ef95325270c9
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
  - python3 -m venv ~/venv && ~/venv/bin/pip install -q -e ~/takead
  - grep -q 'venv/bin/activate' ~/.bashrc || echo 'source ~/venv/bin/activate; export RAY_AUTH_MODE=token' >> ~/.bashrc

head_start_ray_commands:
  - source ~/venv/bin/activate && ray stop
  - >-
    source ~/venv/bin/activate && ulimit -n 65536 &&
    RAY_AUTH_MODE=token ray start --head --port=6379 --dashboard-host=127.0.0.1 --num-cpus=0
    --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats

worker_start_ray_commands:
  - source ~/venv/bin/activate && ray stop
  - >-
    source ~/venv/bin/activate && ulimit -n 65536 &&
    RAY_AUTH_MODE=token ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
