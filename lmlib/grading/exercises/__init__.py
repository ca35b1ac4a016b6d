"""One module per exercise: each declares an Exercise and its tests (see lmlib.grading.spec)."""
