from sigmascope.cli import main

raise SystemExit(main())
