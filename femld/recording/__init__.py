"""Stored runs: rerun recordings read back and re-simulated (:mod:`.replay`), resumable
checkpoints (:mod:`.checkpoint`) and the one version/layout check both use (:mod:`.format`).
The rerun reporter that writes recordings is :mod:`femld.reporters.rerun`; the VTU export is
:mod:`femld.reporters.vtu`."""
