"""The frozen arm model: joints, links, muscles, environments and motions (records only; the
files they are read from are myoarm.host.config's concern)."""

from myoarm.host.model.arm import (
    Actuator,
    Arm,
    Attachment,
    CosineMotion,
    Environment,
    FourierMotion,
    Joint,
    Link,
    Muscle,
    PointMass,
)

Motion = CosineMotion | FourierMotion  # either kind of motion file (host.dynamics.motion)

__all__ = ["Actuator", "Arm", "Attachment", "CosineMotion", "Environment", "FourierMotion",
           "Joint", "Link", "Motion", "Muscle", "PointMass"]
