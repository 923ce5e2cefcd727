"""Access: the token, Host and Origin checks, browser owners and share keys."""
