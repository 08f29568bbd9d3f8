# Who may reach whom, for the lanebus pods (app.kubernetes.io/name: lanebus) of this namespace. Enforced only by
# a network plugin (CNI) that implements NetworkPolicy; elsewhere these objects are accepted and do nothing.
# Every role is a client of the router and listens on nothing, so:
# - no ingress to any lanebus pod, unless a policy below admits it;
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: lanebus-default-deny-ingress
  labels:
    app.kubernetes.io/name: lanebus
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: lanebus
  policyTypes: [Ingress]
---
# - the router's port, 7447/TCP, from the pods of the lanebus roles only (the label app.kubernetes.io/component:
#   the manifests' actor and learner; recorder and monitor for a `lanebus record` or `lanebus monitor` pod
#   started by hand with the labels).
#   The kubelet's probes come from the node, which most network plugins admit whatever the policies say.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: lanebus-router-ingress
  labels:
    app.kubernetes.io/name: lanebus
    app.kubernetes.io/component: router
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: lanebus
      app.kubernetes.io/component: router
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: lanebus
            matchExpressions:
              - {key: app.kubernetes.io/component, operator: In, values: [actor, learner, recorder, monitor]}
      ports:
        - {protocol: TCP, port: 7447}
