import os
import signal
import sys

from .interrupts import interrupted_import, interrupts_held

try:
    with interrupts_held():  # libraries that catch an ImportError would keep a half-loaded one
        from .cli import main
except (KeyboardInterrupt, ImportError) as error:  # Ctrl-C while the libraries load
    if not isinstance(error, KeyboardInterrupt) and not interrupted_import(error):
        raise
    print("interrupted: nothing was started; rerun the same command", file=sys.stderr)
    sys.stderr.flush()
    os._exit(130)  # half-imported native libraries are not torn down

if __name__ == "__main__":
    try:
        main()
    finally:  # the command has ended: a Ctrl-C in the interpreter's teardown changes nothing
        signal.signal(signal.SIGINT, signal.SIG_IGN)
