"""Cloud VLM tools: flight-primitive schemas, prompt builder, VLM client, safety governor."""
