"""The frozen arm model and its TOML configuration."""

from host.model.arm import Arm, Attachment, CosineMotion, Environment, Joint, Link, Muscle
from host.model.errors import ConfigError
from host.model.load import (
    BUILTIN_ENVIRONMENTS,
    CONFIG_DIR,
    DEFAULT_ARM,
    DEFAULT_MOTION,
    environment_label,
    load_arm,
    load_environment,
    load_environments,
    load_motion,
)

__all__ = [
    "BUILTIN_ENVIRONMENTS",
    "CONFIG_DIR",
    "DEFAULT_ARM",
    "DEFAULT_MOTION",
    "Arm",
    "Attachment",
    "ConfigError",
    "CosineMotion",
    "Environment",
    "Joint",
    "Link",
    "Muscle",
    "environment_label",
    "load_arm",
    "load_environment",
    "load_environments",
    "load_motion",
]
