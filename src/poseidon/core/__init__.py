"""What every stage shares: JSON and PLY files with their status, the sheets and schemas users
write, configuration merging, the backend registry and the rule-script helper."""
