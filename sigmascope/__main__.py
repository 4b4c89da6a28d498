from sigmascope.cli import main

if __name__ == "__main__":  # not when a spawned process imports the main module (viewer.static)
    raise SystemExit(main())
