"""``python -m specutils_colorcal.cli ARGS`` runs ``colorcal ARGS``."""

from . import main

raise SystemExit(main())
