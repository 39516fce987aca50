"""Session fixtures of synthetic scenes (generated once per test session by tab_sim; see the scenes issue)."""
