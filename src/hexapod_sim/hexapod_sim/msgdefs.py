"""Moved to :mod:`hexapod_kinematics.msgdefs` (the live view needs the schemas too, and it runs
where no simulator is installed); kept importable here for existing callers."""

from hexapod_kinematics.msgdefs import (  # noqa: F401
    SEPARATOR,
    MessageDefinitionError,
    message_definition,
    normalize_type_name,
    recompute_type_hash,
    share_dirs,
    split_type_name,
    starts_with_stamp,
    type_hash,
)
