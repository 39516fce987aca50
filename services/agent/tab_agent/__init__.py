"""The agent: public grounding API, job queue worker and the Think-Act-Build pipeline."""

__version__ = "0.1.0"
