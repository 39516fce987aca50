"""Plumbing every TAB service shares, so each idea (error envelope, artifact paths, logs, health) has one home."""
