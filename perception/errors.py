"""Typed errors of the perception pipeline. Each message says what is wrong and what to do."""


class PerceptionError(RuntimeError):
    """Base class of every error perception raises; never answered with a default pose."""


class ImageError(PerceptionError, ValueError):
    """A camera image is not what the camera promises (shape, dtype, channels, finiteness)."""


class TagNotFoundError(PerceptionError):
    """A tag the task needs is seen by none of the cameras.

    Attributes:
        tag_ids: the tag ids that were looked for.
        cameras: the names of the cameras tried.
        object_name: the object those tags localise.
    """

    def __init__(self, message: str, *, tag_ids=(), cameras=(), object_name: str | None = None):
        super().__init__(message)
        self.tag_ids = tuple(tag_ids)
        self.cameras = tuple(cameras)
        self.object_name = object_name


class DuplicateTagError(PerceptionError):
    """One tag id is detected twice in one image: two physical tags share an id."""


class InconsistentPoseError(PerceptionError):
    """The pose of an object disagrees between tags or cameras beyond the tolerance."""


class NotUprightError(PerceptionError):
    """An object that should stand upright is measured tilted beyond the tolerance."""


class TagLayoutError(PerceptionError, ValueError):
    """The tag layout is malformed (duplicate ids, unknown object, bad size)."""
