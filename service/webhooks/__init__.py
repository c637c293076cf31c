"""Alert webhooks: every alert POSTed, signed, to each receiver, in order per robot, retried."""
