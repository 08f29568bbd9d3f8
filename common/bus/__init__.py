"""The bus and its protocol: everything a process needs to say and hear things on a run.

    session       Bus: one Zenoh session per process and everything declared on it
    keys          every key expression of lanebus, and the message type each one carries
    lanebus.proto the wire schema (lanebus_pb2 is generated from it by protoc)
    wire          encoding and decoding: the only code that turns arrays into bytes
    validation    what a well-formed message must also mean before a role uses it
    weights       network weights <-> Weights messages, and safetensors checkpoints
    access        the identities and the access control a router applies to them
    credentials   per-run users and passwords, files of mode 0600
    observers     observer sessions, whose slow links never hold up a run
    role          the lifecycle every process of a run shares
"""
