# The coordinator with the learner and the recorder (`lanebus train --roles learner,recorder`): serves the run's
# config, hands out actor ids, archives every message, trains to the budget, sends STOP, evaluates, and ends; its
# run folder (the archive, the checkpoint, the resume state: docs/runs.md) is on the PersistentVolumeClaim.
# The recorder runs in this pod, not a pod of its own, so that the archive is in the run folder: a resumed
# learner catches up from the archive of its run folder (learner/role.py), and `train --resume` starts the
# recorder into the archive's next piece.
# Pod security: the restricted Pod Security Standard (docs/deploying.md, "Kubernetes"); network: network-policy.yaml.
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
      storage: 12Gi   # the archive of a run (every rollout and weights broadcast, zstd) and the run folder
---
apiVersion: batch/v1
kind: Job
metadata:
  name: lanebus-learner
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: learner
spec:
  # A failed pod is retried (up to 3 times, Kubernetes' backoff between them) and the retry continues the run:
  # the command below resumes the newest unfinished run folder of this run on the claim (`lanebus train
  # --resume RUN_DIR`: its config.json, the learner from resume.safetensors and the archive, the recorder into
  # the next piece; docs/runs.md). Within one pod, `train` itself restarts a crashed learner or recorder.
  backoffLimit: 3
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lanebus
        app.kubernetes.io/component: learner
    spec:
      restartPolicy: Never   # each retry a new pod; the failed one stays for `kubectl logs`
      automountServiceAccountToken: false  # no role talks to the Kubernetes API
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001   # the image's user lanebus (deploy/docker/Dockerfile)
        runAsGroup: 10001
        fsGroup: 10001     # the runs claim and the Secret's files are group-owned by it
        fsGroupChangePolicy: OnRootMismatch   # no walk over a large archive at every start
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: learner
          # a pinned tag; after pushing, pin the digest instead: REGISTRY/lanebus@sha256:... (docs/deploying.md)
          image: lanebus:0.1.0
          workingDir: /etc/lanebus
          env:
            - name: LANEBUS_RUN
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: run}}
            - name: LANEBUS_ACTOR_IDS
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: actor-ids}}
            - name: LANEBUS_STEPS
              valueFrom: {configMapKeyRef: {name: lanebus-run, key: steps}}
            # the root filesystem is read-only: the evaluation's reference cache
            # (actors/evaluation/reference_store.py, $XDG_CACHE_HOME/lanebus/references) on its own volume
            - {name: XDG_CACHE_HOME, value: /cache}
            - {name: MPLCONFIGDIR, value: /tmp/matplotlib}
          # `lanebus ARGS` (args below), with `--resume DIR` added when the claim holds a folder of this run
          # (/runs/<run>-<timestamp>[-n]) that has a resume state and no summary.json (the launcher writes it
          # only at a run's end): the newest such folder. Otherwise a fresh run folder under --out /runs.
          command:
            - /bin/sh
            - -c
            - |
              resume=""
              for d in /runs/"${LANEBUS_RUN}"-[0-9][0-9][0-9][0-9][0-9][0-9][0-9][0-9]-[0-9][0-9][0-9][0-9][0-9][0-9]*; do
                if [ -f "$d/resume.safetensors" ] && [ ! -e "$d/summary.json" ]; then resume="$d"; fi
              done
              if [ -n "$resume" ]; then
                echo "lanebus-learner: continuing the run in $resume" >&2
                exec lanebus "$@" --resume "$resume"
              fi
              exec lanebus "$@"
            - lanebus-learner
          args: ["train", "--bus.connect", "tcp/lanebus-router:7447", "--bus.config-file",
                 "secrets/client-coordinator.json5", "--run", "$(LANEBUS_RUN)", "--roles", "learner,recorder",
                 "--actor-ids", "$(LANEBUS_ACTOR_IDS)", "--steps", "$(LANEBUS_STEPS)", "--out", "/runs", "--quiet"]
          # No liveness probe: a batch Job that ends at its budget; a crash ends the container (retried, above),
          # and a probe could kill a learner that is busy but well (a long update, the evaluation at the end).
          # Sized for the coordinator process and the two it starts, the learner (one torch thread; the replay
          # buffer of the shipped configs) and the recorder (decodes, checks and compresses every message), and,
          # at the end, the evaluation's worker processes: up to 8, one per core the pod sees (the node's, not
          # this limit), each importing torch's CPU build (about 220 MiB resident for `import torch` alone,
          # measured with /usr/bin/time on a development machine). Not measured in a cluster: watch
          # `kubectl top pod` and adjust.
          resources:
            requests: {cpu: "2", memory: 2Gi}
            limits: {cpu: "4", memory: 6Gi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: runs, mountPath: /runs}
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
            - {name: cache, mountPath: /cache}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: runs
          persistentVolumeClaim:
            claimName: lanebus-runs
        # the three identities this pod presents, each from its own Secret: the coordinator's client file
        # (--bus.config-file above), and the learner's and the recorder's, which `train` hands the processes
        # it starts (client-<identity>.json5 beside client-coordinator.json5: deploy/launch/processes.py)
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: lanebus-secrets-coordinator
                  items:
                    - {key: client-coordinator.json5, path: client-coordinator.json5}
              - secret:
                  name: lanebus-secrets-learner
                  items:
                    - {key: client-learner.json5, path: client-learner.json5}
              - secret:
                  name: lanebus-secrets-recorder
                  items:
                    - {key: client-recorder.json5, path: client-recorder.json5}
        - name: cache
          emptyDir: {sizeLimit: 1Gi}
        - name: tmp
          emptyDir: {sizeLimit: 256Mi}
