"""``python -m services.viz``: serve the viewing channels live to Foxglove."""

from services.viz.service import main

if __name__ == "__main__":
    raise SystemExit(main())
