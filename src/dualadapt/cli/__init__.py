"""The ``dualadapt`` command line (also ``python -m dualadapt``): the group and its shared handling
in :mod:`~dualadapt.cli.app`, the commands by kind in :mod:`~dualadapt.cli.run` (one scenario),
:mod:`~dualadapt.cli.studies` (many runs) and :mod:`~dualadapt.cli.tools` (tune, excite, bench).

Exit status: 0 done; 1 a simulation diverged (the results written say which and when); 2 bad
input, nothing run (a destination that cannot be written included); 3 an environment or I/O
failure during the work (a disk that filled, memory that ran out: the message says which, and a
``run`` prints its metrics first); 4 an unexpected error (a fault of dualadapt, not of the input:
one line, its traceback saved to the file it names); 130 interrupted (Ctrl-C); 143 terminated
(``kill``).
"""

from .app import main

__all__ = ["main"]
