"""Errors of the co-simulation layer; each message names the file and element at fault."""


class SSPError(ValueError):
    """A malformed or inconsistent SSP / SSD / SSV (message names the file and element)."""


class CosimError(RuntimeError):
    """A co-simulation that cannot start or cannot go on (message names the component)."""
