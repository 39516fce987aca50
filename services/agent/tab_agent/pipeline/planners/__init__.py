"""The two planners over the tool registry: `skill` (a deterministic executor of the skill's steps) and `react`
(the paper's Thought/Action loop, an LLM choosing each step)."""
