"""``python -m thzcore``: the ``thz`` command line."""

from .cli import main

raise SystemExit(main())
