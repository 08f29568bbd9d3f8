# The Zenoh router every role connects to (user/password + access control: deploy/zenoh/router-acl.json5).
# Pod security: the restricted Pod Security Standard (docs/deploying.md, "Kubernetes"); network: network-policy.yaml.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: lanebus-router
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: router
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: lanebus
      app.kubernetes.io/component: router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lanebus
        app.kubernetes.io/component: router
    spec:
      automountServiceAccountToken: false  # no role talks to the Kubernetes API
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001   # the image's user lanebus (deploy/docker/Dockerfile)
        runAsGroup: 10001
        fsGroup: 10001     # the Secret's files are group-owned by it (defaultMode 0440 below)
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: router
          # a pinned tag; after pushing, pin the digest instead: REGISTRY/lanebus@sha256:... (docs/deploying.md)
          image: lanebus:0.1.0
          workingDir: /etc/lanebus
          args: ["router", "--bus.config-file", "zenoh/router-acl.json5", "--bus.listen", "tcp/0.0.0.0:7447"]
          env:
            - {name: XDG_CACHE_HOME, value: /tmp/cache}     # the root filesystem is read-only: caches in /tmp
            - {name: MPLCONFIGDIR, value: /tmp/matplotlib}
          ports:
            - name: zenoh
              containerPort: 7447
          # a Zenoh router has no health endpoint: a TCP connect to its port is what a role does first
          readinessProbe:
            tcpSocket: {port: zenoh}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: zenoh}
            initialDelaySeconds: 15
            periodSeconds: 10
            failureThreshold: 6   # a minute refusing connections: Zenoh's own lease is 60 s (common/bus/session.py)
          # Sized for one Python process holding the Zenoh router (no torch) that forwards every rollout and
          # weights broadcast of the run; not measured: raise the CPU limit first if actors see the router lag
          # (a throttled router slows every role of the run).
          resources:
            requests: {cpu: 250m, memory: 128Mi}
            limits: {cpu: "2", memory: 512Mi}
          securityContext:
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: zenoh, mountPath: /etc/lanebus/zenoh, readOnly: true}
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: zenoh
          configMap:
            name: lanebus-zenoh
        # only the router's own file: users.txt, every identity's `user:password` line (router-acl.json5 reads
        # secrets/users.txt). For router-tls/-mtls.json5 add router.pem and router.key (and ca.pem for mutual
        # TLS) to the Secret and here. The CA's key is never in a Secret.
        - name: secrets
          secret:
            secretName: lanebus-secrets-router
            defaultMode: 0440
            items:
              - {key: users.txt, path: users.txt}
        - name: tmp
          emptyDir: {sizeLimit: 64Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: lanebus-router
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: router
spec:
  selector:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: router
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
