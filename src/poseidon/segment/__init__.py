"""The segment stage (paper 3.6): object masks from a backend picked by name, their convex hulls,
masks.json and the QA sheet."""
