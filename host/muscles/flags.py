"""Per-muscle, per-sample flags of the estimator (an integer bitmask in CSV files)."""

from enum import IntFlag


class MuscleFlag(IntFlag):
    """Why a sample's muscle state is not a plain solution of docs/method.md §6.

    SATURATED       1  the agonist at full activation (a = 1) cannot make the required force:
                       a is reported as 1 and the tendon force as the required one.
    INFEASIBLE      2  no muscle of the joint can make the required torque: no muscle pulls
                       that way, or the agonist is slack (its path is shorter than its tendon
                       can be at the required force) or a tendon of the joint would rupture.
                       Lengths/activation that do not exist are NaN, never invented.
    TENDON_RUPTURE  4  the tendon force would exceed 3.5 F0 (strain above 10 %, eq. 9, 13).
    SLACK           8  the musculotendon path is shorter than the tendon slack length: the
                       muscle carries no force and its fiber length is undefined (NaN).
    NO_DATA        16  (replay) the sample lies in a gap of the measurement: no estimate was
                       made, every state is NaN.
    """

    NONE = 0
    SATURATED = 1
    INFEASIBLE = 2
    TENDON_RUPTURE = 4
    SLACK = 8
    NO_DATA = 16


# A joint's torque is reproduced by its muscles unless one of them carries one of these.
TORQUE_NOT_REPRODUCED = MuscleFlag.SATURATED | MuscleFlag.INFEASIBLE | MuscleFlag.TENDON_RUPTURE


# One line per bit for --help and the README (the class docstring has the full text).
FLAG_MEANINGS = {
    MuscleFlag.SATURATED: "a = 1 cannot make the required force (a written as 1)",
    MuscleFlag.INFEASIBLE: "no muscle of the joint can make the torque (values nan)",
    MuscleFlag.TENDON_RUPTURE: "tendon force would exceed 3.5 F0 (strain > 10 %)",
    MuscleFlag.SLACK: "path shorter than the tendon slack length: no force, fiber length nan",
    MuscleFlag.NO_DATA: "replay: a gap in the measurement, no estimate (values nan)",
}


def describe_flags() -> str:
    """One line per bit: value, name, meaning."""
    return "\n".join(f"{int(f):>3}  {f.name:<15} {FLAG_MEANINGS[f]}" for f in FLAG_MEANINGS)
