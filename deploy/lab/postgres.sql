-- The lab's job store: one role and one database, owned by the role. Run as the database's
-- superuser: sudo -u postgres psql -f deploy/lab/postgres.sql
-- The services create and migrate their tables themselves at their first start.
CREATE ROLE s2gate LOGIN;
-- For services on other hosts, give the role a password (kept in their ~/.pgpass):
-- ALTER ROLE s2gate PASSWORD '...';
CREATE DATABASE s2gate OWNER s2gate ENCODING 'UTF8';
REVOKE ALL ON DATABASE s2gate FROM PUBLIC;
