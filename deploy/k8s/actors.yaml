# Actors: identical replicas, each handed a free actor id by the coordinator.
#   kubectl scale deployment/lanebus-actor --replicas=16
# (at most the run's actor-ids; scale to 0 when the run has ended: a Deployment restarts exited pods).
# Pod security: the restricted Pod Security Standard (docs/deploying.md, "Kubernetes"); network: network-policy.yaml.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: lanebus-actor
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: actor
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: lanebus
      app.kubernetes.io/component: actor
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lanebus
        app.kubernetes.io/component: actor
    spec:
      automountServiceAccountToken: false  # no role talks to the Kubernetes API
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001   # the image's user lanebus (deploy/docker/Dockerfile)
        runAsGroup: 10001
        fsGroup: 10001     # the Secret's files are group-owned by it (defaultMode 0440 below)
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: actor
          # a pinned tag; after pushing, pin the digest instead: REGISTRY/lanebus@sha256:... (docs/deploying.md)
          image: lanebus:0.1.0
          workingDir: /etc/lanebus
          env:
            - name: LANEBUS_RUN
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: run}}
            - {name: XDG_CACHE_HOME, value: /tmp/cache}     # the root filesystem is read-only: caches in /tmp
            - {name: MPLCONFIGDIR, value: /tmp/matplotlib}
          args: ["actor", "--bus.connect", "tcp/lanebus-router:7447", "--bus.config-file",
                 "secrets/client-actor.json5", "--run", "$(LANEBUS_RUN)"]
          # No liveness probe: the actor is the container's process 1, so a crash ends the container and the
          # Deployment starts another; lanebus has no health endpoint, and an actor that is alive but stuck is
          # what the run itself sees (its liveliness token, Zenoh's 60 s lease). A probe that only checks the
          # process would repeat what the kubelet already knows.
          # Sized for one actor process: one environment and its policy network on one core (lanebus limits
          # torch to one thread), with torch's CPU build imported; the memory limit leaves room above the
          # request for the imports at start. Not measured in a cluster: watch `kubectl top pod` and adjust.
          resources:
            requests: {cpu: "1", memory: 512Mi}
            limits: {cpu: "1", memory: 1Gi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        # only the actor identity's client file (its password; presented by --bus.config-file above)
        - name: secrets
          secret:
            secretName: lanebus-secrets-actor
            defaultMode: 0440
            items:
              - {key: client-actor.json5, path: client-actor.json5}
        - name: tmp
          emptyDir: {sizeLimit: 256Mi}
