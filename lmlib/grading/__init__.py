"""The course grader: checks exercise notebooks locally and grades batches of submissions."""
