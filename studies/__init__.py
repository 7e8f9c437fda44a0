"""Studies: one script per thesis section or design question, each writing to results/<study>/."""
