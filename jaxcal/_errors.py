"""The exception raised for input that jaxcal cannot use."""


class JaxcalInputError(ValueError):
    """Bad user input (shape, range, unknown name, malformed file): the message names what is wrong."""
