"""huskyloc: learned visual localisation and waypoint navigation for a Clearpath Husky.

Importing this package is cheap: it pulls in neither OpenCV, ONNX Runtime, MuJoCo, pyserial
nor torch; each verb imports what it needs.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
