# The run every pod joins: its name (change it for each run), and how many actor ids the learner accepts.
# Before `kubectl apply -f deploy/k8s/`, create the Secret the pods mount at /etc/lanebus/secrets
# (docs/deploying.md, "Kubernetes"):
#   kubectl create secret generic lanebus-secrets --from-file=secrets/
# with secrets/users.txt (the router's `identity:password` lines) and the filled client configs
# secrets/client-{coordinator,learner,actor,recorder,monitor}.json5 (copies of deploy/zenoh/client-*.json5).
apiVersion: v1
kind: ConfigMap
metadata:
  name: lanebus-run
  labels:
    app.kubernetes.io/name: lanebus
data:
  run: k8s
  actor-ids: "64"
  steps: "8000"
