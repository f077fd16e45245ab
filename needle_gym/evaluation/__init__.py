"""Evaluation: running episodes, the localizer's and the tracker's studies, as a library."""
