"""The simulated VLM: a test double speaking the OpenAI chat-completions protocol, answering from ground truth.

It is not a model. It recognises the vlm-proxy's prompts by their opening phrases, identifies the frames it is
shown by image content, and answers from a synthetic scene's ground truth with configurable, seeded errors.
"""
