"""``python -m thzcore.cli``: the ``thz`` command line."""

from . import main

raise SystemExit(main())
