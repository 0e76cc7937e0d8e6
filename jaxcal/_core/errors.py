"""The exceptions jaxcal raises."""


class JaxcalError(Exception):
    """Base of every exception jaxcal raises on purpose."""


class JaxcalInputError(JaxcalError, ValueError):
    """Bad user input (shape, range, unknown name, malformed file): the message names what is wrong."""


class IdentificationError(JaxcalError, RuntimeError):
    """An identification asked to ``throw`` did not converge; ``result`` holds its diagnostics."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result
