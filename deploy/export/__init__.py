"""A trained policy taken out of lanebus, for a stack that runs it on its own.

    onnx_policy    `lanebus export CHECKPOINT --onnx FILE`: the checkpoint's greedy policy as an ONNX graph
                   (raw observation in; action and Q-values or logits out; the action mask an input where the
                   task has one), its observation, actions and run config in the model's metadata
"""
