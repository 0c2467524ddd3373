# The image of every Ray node (KubeRay) with TakeAD installed:
#   docker build -f deploy/Dockerfile -t takead:0.1.0 .
#   docker build -f deploy/Dockerfile --build-arg BASE=rayproject/ray:2.60.0-py311-gpu -t takead:0.1.0-gpu .
ARG BASE=rayproject/ray:2.60.0-py311-cpu
FROM ${BASE}
COPY --chown=ray:users pyproject.toml README.md /home/ray/takead/
COPY --chown=ray:users deploy/constraints.txt /home/ray/takead/deploy/
COPY --chown=ray:users takead /home/ray/takead/takead
COPY --chown=ray:users actors /home/ray/takead/actors
COPY --chown=ray:users learner /home/ray/takead/learner
RUN pip install --no-cache-dir -c /home/ray/takead/deploy/constraints.txt /home/ray/takead
