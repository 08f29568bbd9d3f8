# The run every pod joins: its name (change it for each run), and how many actor ids the learner accepts.
# Before `kubectl apply -f deploy/k8s/`, create one Secret per identity (docs/deploying.md, "Kubernetes"); each
# pod mounts only its own files of them at /etc/lanebus/secrets:
#   lanebus-secrets-router       users.txt (every identity's `user:password` line)   the router
#   lanebus-secrets-coordinator  client-coordinator.json5                            the learner's Job
#   lanebus-secrets-learner      client-learner.json5                                the learner's Job
#   lanebus-secrets-actor        client-actor.json5                                  the actors
#   lanebus-secrets-recorder     client-recorder.json5                               the learner's Job (its recorder)
# (the client files: copies of deploy/zenoh/client-*.json5 with the passwords filled in). The CA's key is never
# in a Secret.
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
