"""The tutorial notebooks' support code (coursework check cells live in `tutorial.checks`)."""
