"""The frozen arm model: joints, links, muscles, environments and motions (records only; the
files they are read from are myoarm.host.config's concern)."""

from myoarm.host.model.arm import Arm, Attachment, CosineMotion, Environment, Joint, Link, Muscle

__all__ = ["Arm", "Attachment", "CosineMotion", "Environment", "Joint", "Link", "Muscle"]
