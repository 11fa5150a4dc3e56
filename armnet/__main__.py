from armnet.cli import main

raise SystemExit(main())
