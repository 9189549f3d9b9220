from a2j.cli import main

raise SystemExit(main())
