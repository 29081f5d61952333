"""The `tpgp` application: the command line that joins skills, robot and perception."""
