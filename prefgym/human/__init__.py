"""Real people in the loop: terminal and browser front ends, and resumable sessions."""
