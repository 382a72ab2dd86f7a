"""The SiamError hierarchy: every failure a user can cause or meet has a class and a clear message."""


class SiamError(Exception):
    """Base class of every error siam raises on purpose; the CLI turns it into exit code 2."""

    exit_code = 2


class InvalidInputError(SiamError):
    """An argument, file or field is not what the contract expects."""


class ConfigError(InvalidInputError):
    """A configuration holds values out of range; ``problems`` each start with the field's flag
    as the config names it alone (``--voxel``), which a command nesting the config prefixes."""

    def __init__(self, config_type: type, problems: list[str]) -> None:
        super().__init__(format_problems(config_type.__name__, problems))
        self.config_type = config_type
        self.problems = problems


class ContractError(InvalidInputError):
    """A data contract (``siam.types``) was built from values that break it."""


class UnknownNameError(InvalidInputError):
    """A name (category, part, registry key) is not one of the valid ones."""


class CaptureFormatError(InvalidInputError):
    """A capture folder is missing a file or holds inconsistent data."""


class InconsistentCaptureError(InvalidInputError):
    """The parts of a capture do not belong together: its model does not explain it."""


class ObjectFormatError(InvalidInputError):
    """An object description (URDF, MJCF) does not parse or describes no articulated object."""


class UnreachableError(SiamError):
    """The robot cannot reach a pose the interaction needs."""


class NotVisibleError(UnreachableError):
    """No movable part shows in the view the robot took; another viewpoint may show one."""


class NothingLikelyMovableError(NotVisibleError):
    """The interaction prior rates no point in view movable enough; ``best`` is the highest
    movable-part probability it gave a point facing the camera."""

    def __init__(self, message: str, best: float) -> None:
        super().__init__(message)
        self.best = best


class NoMotionError(SiamError):
    """Nothing moved between the pre- and post-interaction observations."""


class EstimationError(SiamError):
    """An estimation stage could not produce a result."""


class ExportError(SiamError):
    """An exported model failed validation."""


def format_problems(where: str, problems: list[str]) -> str:
    """One message listing every problem found at ``where``."""
    if len(problems) == 1:
        return f"{where}: {problems[0]}"
    return f"{where}: {len(problems)} problems:\n" + "\n".join(f"  - {p}" for p in problems)
