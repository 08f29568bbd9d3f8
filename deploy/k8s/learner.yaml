# The coordinator with the learner (`lanebus train --roles learner`): serves the run's config, hands out actor
# ids, trains to the budget, sends STOP, evaluates, and ends; its run folder is on the PersistentVolumeClaim.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: lanebus-runs
  labels:
    app.kubernetes.io/name: lanebus
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 2Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: lanebus-learner
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: learner
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lanebus
        app.kubernetes.io/component: learner
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: learner
          image: lanebus:latest
          workingDir: /etc/lanebus
          env:
            - name: LANEBUS_RUN
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: run}}
            - name: LANEBUS_ACTOR_IDS
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: actor-ids}}
            - name: LANEBUS_STEPS
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: steps}}
          args: ["train", "--bus.connect", "tcp/lanebus-router:7447", "--bus.config-file",
                 "secrets/client-coordinator.json5", "--run", "$(LANEBUS_RUN)", "--roles", "learner",
                 "--actor-ids", "$(LANEBUS_ACTOR_IDS)", "--steps", "$(LANEBUS_STEPS)", "--out", "/runs", "--quiet"]
          resources:
            requests: {cpu: "1", memory: 1Gi}
          volumeMounts:
            - {name: runs, mountPath: /runs}
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: lanebus-runs
        - name: secrets
          secret:
            secretName: lanebus-secrets
