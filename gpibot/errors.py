"""The one exception type that the command line turns into a clear message."""


class GpibotError(Exception):
    """A user-facing failure: bad input, an unfit design, an unreachable device.

    The message must name what is wrong (the file, the field, the byte) and, where it can,
    what was expected. The CLI prints it without a traceback and exits with status 2.
    """


class DesignError(GpibotError):
    """A controller or observer design that cannot work (not Hurwitz, wrong order, ...)."""


class SignalError(GpibotError):
    """A bad value at run time: a non-positive time step, a NaN measurement, a wrong shape."""
