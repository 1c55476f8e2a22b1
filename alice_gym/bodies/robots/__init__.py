"""The robots body: differential-drive robots as objects, in pymunk (report 9.4.1)."""
