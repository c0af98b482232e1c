"""What leaves the simulator for a robot: ONNX/TorchScript policies with their decode spec, 1 kHz joint
trajectories and their limit report against the Panda and FR3 tables."""
