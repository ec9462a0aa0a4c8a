import os
import signal
import sys

try:
    from .cli import main
except KeyboardInterrupt:  # Ctrl-C while the libraries load: nothing has started
    print("interrupted: nothing was started; rerun the same command", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)  # half-imported native libraries are not torn down

if __name__ == "__main__":
    try:
        main()
    finally:  # the command has ended: a Ctrl-C in the interpreter's teardown changes nothing
        signal.signal(signal.SIGINT, signal.SIG_IGN)
