"""Command-line tools that talk to a running system: topic list/echo/hz and the transport bench."""
