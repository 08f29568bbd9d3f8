# The Zenoh router every role connects to (user/password + access control: deploy/zenoh/router-acl.json5).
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
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: router
          image: lanebus:latest
          workingDir: /etc/lanebus
          args: ["router", "--bus.config-file", "zenoh/router-acl.json5", "--bus.listen", "tcp/0.0.0.0:7447"]
          ports:
            - name: zenoh
              containerPort: 7447
          readinessProbe:
            tcpSocket:
              port: zenoh
          resources:
            requests: {cpu: 250m, memory: 128Mi}
          volumeMounts:
            - {name: zenoh, mountPath: /etc/lanebus/zenoh, readOnly: true}
            - {name: secrets, mountPath: /etc/lanebus/secrets, readOnly: true}
      volumes:
        - name: zenoh
          configMap:
            name: lanebus-zenoh
        - name: secrets
          secret:
            secretName: lanebus-secrets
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
