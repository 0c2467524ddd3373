# `takead run` as a RayJob on the RayCluster of raycluster.yaml (clusterSelector): the cluster and
# its run-directory volume outlive the job, so a failed or stopped job is continued by applying
# this again (--auto-resume picks the run up from its last completed stage; backoffLimit retries
# do the same).
#
#   kubectl apply -f deploy/kuberay/rayjob.yaml
#   kubectl logs -f job/takead-run                 # the submitter's log = the job's log
#   kubectl exec -it <head pod> -- takead scale --actors 16   # resize the rollout pool
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: takead-run
spec:
  clusterSelector:
    ray.io/cluster: takead
  submissionMode: K8sJobMode
  backoffLimit: 2
  entrypoint: >-
    takead run --preset default --rounds 4 --actors 8 --out /data/runs/default --auto-resume
    --set rollout.resource=rollout
  entrypointResources: '{"learner": 1}'
  runtimeEnvYAML: |
    env_vars:
      PYTHONUNBUFFERED: "1"
