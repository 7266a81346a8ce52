"""The VLM stand-in: its privileged map pilot, its endpoint and the case study."""
