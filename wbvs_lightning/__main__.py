import os
import signal
import sys

try:
    from .cli import main
except (KeyboardInterrupt, ImportError) as error:  # Ctrl-C while the libraries load
    if isinstance(error, ImportError) and not isinstance(
        error.__cause__ or error.__context__, KeyboardInterrupt
    ):
        raise
    print("interrupted: nothing was started; rerun the same command", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)  # half-imported native libraries are not torn down

if __name__ == "__main__":
    try:
        main()
    finally:  # the command has ended: a Ctrl-C in the interpreter's teardown changes nothing
        signal.signal(signal.SIGINT, signal.SIG_IGN)
