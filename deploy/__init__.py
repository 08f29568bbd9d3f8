"""lanebus.deploy, the top floor: the command line, runs on hosts, tools to watch and replay them.

    cli/        the `lanebus` command: one table of verbs, their parsers
    launch/     `lanebus train`: the launcher, the coordinator, roles on cores, the router, Zenoh configs
    archive/    the recorder role, `lanebus replay`, offline learning from archives
    observe/    watching a run: monitor, plot, inspect, the Foxglove bridge
    export/     a trained policy out of lanebus: `lanebus export --onnx`, its greedy policy as an ONNX graph
    configs/    example run configs (TOML)
    docker/, k8s/, zenoh/   deployment files: image and compose, Kubernetes manifests, router/client configs
"""
