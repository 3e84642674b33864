"""SoftMimicGen: generate many deformable-object manipulation demos from a few, as LeRobotDatasets."""

__version__ = "0.1.0"
