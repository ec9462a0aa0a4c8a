"""Telling a Ctrl-C apart from a failure while the native libraries load (standard library
only, so that ``__main__`` can ask before anything heavy is imported)."""


def interrupted_import(error: BaseException) -> bool:
    """Whether Ctrl-C hit a native library as it loaded: its module init fails with an
    ``ImportError`` ("initialization failed") raised from the ``KeyboardInterrupt``."""
    cause = error.__cause__ or error.__context__
    return isinstance(error, ImportError) and isinstance(cause, KeyboardInterrupt)
