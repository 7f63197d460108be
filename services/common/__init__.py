"""Small ML helpers shared by the services that train a network: checkpoint format, metrics."""
