"""``python -m recovery`` runs the ``ugv-recovery`` command line."""

from recovery.cli import main

raise SystemExit(main())
