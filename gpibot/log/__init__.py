"""Session logs in MCAP: a crash-safe writer and a tolerant reader. Topics and schemas are in
`gpibot.log.schemas`."""

from gpibot.log.reader import Session, read_session
from gpibot.log.writer import LogError, SessionWriter

__all__ = ["LogError", "Session", "SessionWriter", "read_session"]
