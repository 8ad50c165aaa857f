"""The one base class of the errors a user can cause (bad ids, specs, files); the CLI prints them."""


class DroneOfflineError(ValueError):
    """An error in what the user asked for, reported as one line without a traceback."""
