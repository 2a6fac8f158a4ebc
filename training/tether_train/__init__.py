"""Training for tether's learned skills.

Datasets come from the runtime (`tether collect`), in the LeRobot v3 layout; models go out as
ONNX graphs with a TOML manifest each, which the Rust host runs through ONNX Runtime.
"""

__version__ = "0.1.0"
