"""The rig's one exception."""

class RigError(RuntimeError):
    pass
