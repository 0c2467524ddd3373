# TakeAD on Kubernetes with KubeRay (>= 1.5.1 for authOptions; checked against KubeRay v1.7.0's CRD).
#
#   docker build -f deploy/Dockerfile -t <registry>/takead:0.1.0 . && docker push <registry>/takead:0.1.0
#   (GPU image: --build-arg BASE=rayproject/ray:2.60.0-py311-gpu -t <registry>/takead:0.1.0-gpu)
#   kubectl apply -f deploy/kuberay/raycluster.yaml      # this RayCluster + the run-directory volume
#   kubectl apply -f deploy/kuberay/rayjob.yaml          # takead run on it
#   kubectl port-forward svc/takead-head-svc 8265:8265   # dashboard + job API on localhost only
#
# Groups: the head runs Ray's control plane only (num-cpus 0); `learner` is one GPU pod that hosts
# the job's driver (the RayJob asks for the `learner` resource), the replay store, the learner and
# the run directory (a PersistentVolumeClaim mounted at /data, so --resume survives pod restarts);
# `rollout` pods (0..16) are added and removed by the in-tree autoscaler as rollout actors (1 CPU
# + 1 `rollout` each) come and go; `takead scale --actors N` requests exactly N of them.
#
# Safe defaults: token authentication (authOptions; KubeRay creates the secret and sets
# RAY_AUTH_MODE/RAY_AUTH_TOKEN in every container), the head Service is ClusterIP (no external
# address: use kubectl port-forward). Never expose 8265 through a LoadBalancer or Ingress.
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: takead
  labels:
    app.kubernetes.io/name: takead
spec:
  rayVersion: "2.60.0"
  authOptions:
    mode: token
  enableInTreeAutoscaling: true
  autoscalerOptions:
    version: v2
    upscalingMode: Default
    idleTimeoutSeconds: 300
    resources:
      limits: {cpu: 500m, memory: 512Mi}
      requests: {cpu: 500m, memory: 512Mi}
  headGroupSpec:
    serviceType: ClusterIP
    rayStartParams:
      num-cpus: "0"
      metrics-export-port: "8080"
    template:
      spec:
        containers:
          - name: ray-head
            image: takead:0.1.0
            ports:
              - {containerPort: 6379, name: gcs}
              - {containerPort: 8265, name: dashboard}
              - {containerPort: 10001, name: client}
              - {containerPort: 8080, name: metrics}
            resources:
              limits: {cpu: "2", memory: 8Gi}
              requests: {cpu: "2", memory: 8Gi}
  workerGroupSpecs:
    - groupName: learner
      replicas: 1
      minReplicas: 1
      maxReplicas: 1
      rayStartParams:
        num-gpus: "1"
        resources: '"{\"learner\": 1}"'
        metrics-export-port: "8080"
      template:
        spec:
          containers:
            - name: ray-worker
              image: takead:0.1.0-gpu
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                limits: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
                requests: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
              volumeMounts:
                - {name: runs, mountPath: /data}
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: takead-runs
    - groupName: rollout
      replicas: 0
      minReplicas: 0
      maxReplicas: 16
      rayStartParams:
        num-cpus: "4"
        resources: '"{\"rollout\": 4}"'
        metrics-export-port: "8080"
      template:
        spec:
          containers:
            - name: ray-worker
              image: takead:0.1.0
              ports:
                - {containerPort: 8080, name: metrics}
              resources:
                limits: {cpu: "4", memory: 8Gi}
                requests: {cpu: "4", memory: 8Gi}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: takead-runs
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 50Gi
