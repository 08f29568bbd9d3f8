# Actors: identical replicas, each handed a free actor id by the coordinator.
#   kubectl scale deployment/lanebus-actor --replicas=16
# (at most the run's actor-ids; scale to 0 when the run has ended: a Deployment restarts exited pods).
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
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: actor
          image: lanebus:latest
          workingDir: /etc/lanebus
          env:
            - name: LANEBUS_RUN
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: run}}
          args: ["actor", "--bus.connect", "tcp/lanebus-router:7447", "--bus.config-file",
                 "secrets/client-actor.json5", "--run", "$(LANEBUS_RUN)"]
          resources:
            requests: {cpu: "1", memory: 512Mi}
            limits: {cpu: "1"}
          volumeMounts:
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
      volumes:
        - name: secrets
          secret:
            secretName: lanebus-secrets
