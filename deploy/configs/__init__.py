"""Example run configs (TOML): lanebus train --config deploy/configs/<name>.toml"""
