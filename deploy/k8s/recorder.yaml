# The recorder: archives every message of the run to MCAP on its own PersistentVolumeClaim.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: lanebus-archive
  labels:
    app.kubernetes.io/name: lanebus
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: lanebus-recorder
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: recorder
spec:
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lanebus
        app.kubernetes.io/component: recorder
    spec:
      restartPolicy: OnFailure   # a restarted recorder continues the archive in its next piece
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: recorder
          image: lanebus:latest
          workingDir: /etc/lanebus
          env:
            - name: LANEBUS_RUN
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: run}}
          args: ["record", "--bus.connect", "tcp/lanebus-router:7447", "--bus.config-file",
                 "secrets/client-recorder.json5", "--run", "$(LANEBUS_RUN)",
                 "--archive", "/archive/$(LANEBUS_RUN)/archive.mcap"]
          resources:
            requests: {cpu: 250m, memory: 256Mi}
          volumeMounts:
            - {name: archive, mountPath: /archive}
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
      volumes:
        - name: archive
          persistentVolumeClaim:
            claimName: lanebus-archive
        - name: secrets
          secret:
            secretName: lanebus-secrets
