"""The simulated-time evaluator: flights, the policies they fly, the scheduled pipeline,
the latency files, the privileged expert and the VLM module in simulated time."""
