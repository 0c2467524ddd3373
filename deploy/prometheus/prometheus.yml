# Prometheus scrape setup for a Ray cluster, as Ray documents it: every Ray node's metrics agent is
# listed by the head node in <temp-dir>/prom_metrics_service_discovery.json (default temp-dir
# /tmp/ray), refreshed as nodes come and go. Run Prometheus on the head node:
#
#   prometheus --config.file=deploy/prometheus/prometheus.yml --web.listen-address=127.0.0.1:9090
#
# (Ray writes the same file, pointing at its session, to
#  /tmp/ray/session_latest/metrics/prometheus/prometheus.yml.) On Kubernetes use
# deploy/kuberay/podmonitor.yaml with the Prometheus operator instead.
global:
  scrape_interval: 10s
  evaluation_interval: 10s

scrape_configs:
  - job_name: ray
    file_sd_configs:
      - files:
          - /tmp/ray/prom_metrics_service_discovery.json
