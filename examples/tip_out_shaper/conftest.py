"""pytest's root of the example: its folder is on sys.path, so a plain pytest finds the package."""
