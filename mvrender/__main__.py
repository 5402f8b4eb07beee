from mvrender.cli import main

raise SystemExit(main())
