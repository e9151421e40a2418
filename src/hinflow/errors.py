"""User-facing errors: the CLI prints these as one line (no traceback) and exits with status 2."""


class HinflowError(Exception):
    """Bad input a user can fix: the message names the problem and the valid choices."""


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_at_least(cfg, minimum: float, *names: str) -> None:
    """Refuse a numeric option below `minimum` (None means "default" and passes), naming the option as typed."""
    for name in names:
        value = getattr(cfg, name)
        if value is not None and value < minimum:
            raise HinflowError(f"{_flag(name)} must be at least {minimum}, not {value}")


def check_within(cfg, name: str, low: float, high: float, high_open: bool = False) -> None:
    """Refuse a numeric option outside [low, high] (or [low, high) with `high_open`)."""
    value = getattr(cfg, name)
    if value is not None and not (low <= value and (value < high if high_open else value <= high)):
        raise HinflowError(f"{_flag(name)} must be in [{low}, {high}{')' if high_open else ']'}, not {value}")


def check_positive(cfg, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        if value is not None and not value > 0:
            raise HinflowError(f"{_flag(name)} must be above 0, not {value}")
