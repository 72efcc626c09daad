"""The error of an unusable registration input or config (a template, TPS-RPM's points, a
registration method)."""


class RegistrationError(ValueError):
    """Unusable registration input or config; the message names the field."""
