"""What every fleet process shares around its work: its Zenoh session, its
command line's value types, exit statuses and start-up, signals and its main loop, systemd
notify, real-time priority, the dry run and the silence warning."""
