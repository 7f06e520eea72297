"""Configuration files → frozen records: arm, environment (load.py), motion (motions.py),
hardware (hardware.py); the built-in files by name (builtin.py). File formats: docs/formats.md."""

from myoarm.host.config.builtin import (
    CONFIG_DIR,
    KINDS,
    builtin_file,
    builtin_name,
    builtin_names,
    catalog,
    resolve,
)
from myoarm.host.config.hardware import DEFAULT_HARDWARE, Hardware, JointServo, load_hardware
from myoarm.host.config.load import (
    BUILTIN_ENVIRONMENTS,
    DEFAULT_ARM,
    environment_label,
    load_arm,
    load_environment,
    load_environments,
)
from myoarm.host.config.motions import DEFAULT_MOTION, load_motion

__all__ = [
    "BUILTIN_ENVIRONMENTS",
    "CONFIG_DIR",
    "DEFAULT_ARM",
    "DEFAULT_HARDWARE",
    "DEFAULT_MOTION",
    "KINDS",
    "Hardware",
    "JointServo",
    "builtin_file",
    "builtin_name",
    "builtin_names",
    "catalog",
    "environment_label",
    "load_arm",
    "load_environment",
    "load_environments",
    "load_hardware",
    "load_motion",
    "resolve",
]
