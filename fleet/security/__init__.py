"""Mutual TLS and Zenoh access control for a fleet: its keys (:mod:`.certs`), the router's
access-control rules (:mod:`.acl`) and the key directory ``fleet keys`` writes (:mod:`.keydir`).
See docs/security.md."""
