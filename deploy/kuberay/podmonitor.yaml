# Prometheus operator scrape of every Ray pod of the cluster (KubeRay's documented setup): each
# pod's metrics agent serves Ray's and TakeAD's metrics on its `metrics` port (8080, see
# raycluster.yaml). Ray's pods carry `ray.io/is-ray-node: "yes"`; `ray_io_cluster` is kept as a label.
apiVersion: monitoring.coreos.com/v1
kind: PodMonitor
metadata:
  name: takead-ray
  labels:
    release: prometheus  # the label your Prometheus selects PodMonitors by
spec:
  jobLabel: takead-ray
  namespaceSelector:
    matchNames: [default]  # where the RayCluster runs
  selector:
    matchLabels:
      ray.io/is-ray-node: "yes"
  podMetricsEndpoints:
    - port: metrics
      relabelings:
        - sourceLabels: [__meta_kubernetes_pod_label_ray_io_cluster]
          targetLabel: ray_io_cluster
