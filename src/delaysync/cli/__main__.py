from . import main

raise SystemExit(main())  # python -m delaysync.cli, as when cli was one module
