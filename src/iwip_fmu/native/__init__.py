"""C sources (package data): the FMUs' native loader."""
