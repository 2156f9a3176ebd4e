from smm_studio.cli import main

raise SystemExit(main())
