"""Leaves of the package, imported by every layer and importing nothing of it but each other: Pepper's arm joints and
limits, atomic and canonical files, the captured dataset's layout, artifacts with sha256 manifests, the pinned
numeric kernels, intervals, image sheets, timing, and the host record."""
