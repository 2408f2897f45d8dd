"""The `rilnav` command line: a thin layer over the library."""
