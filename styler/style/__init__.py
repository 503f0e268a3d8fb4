"""The emotional transform: basic periods, the paper's speed and amplitude parts, learn/style."""
