/* Key files for the Linux port (see keyfile.h). Messages name the file, never the key. */
#include "keyfile.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include "iwip/sha256.h"

static int hexval(int c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'a' && c <= 'f')
        return c - 'a' + 10;
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    return -1;
}

/* R60: exactly 64 hex digits, optionally followed by one "\n" or "\r\n", nothing else. */
int iwip_key_parse(const char *text, size_t n, uint8_t key[IWIP_KEY_SIZE], char *why, size_t whylen)
{
    size_t i, digits = n;
    if (n >= 1 && text[n - 1] == '\n')
        digits = (n >= 2 && text[n - 2] == '\r') ? n - 2 : n - 1;
    for (i = 0; i < digits; i++)
        if (hexval((unsigned char)text[i]) < 0) {
            snprintf(why, whylen, "a byte that is not a hex digit at offset %zu (exactly %d hex digits and an "
                     "optional newline are allowed)", i, 2 * IWIP_KEY_SIZE);
            iwip_wipe(key, IWIP_KEY_SIZE);
            return -1;
        }
    if (digits != 2 * IWIP_KEY_SIZE) {
        snprintf(why, whylen, "%zu hex digits, exactly %d needed", digits, 2 * IWIP_KEY_SIZE);
        iwip_wipe(key, IWIP_KEY_SIZE);
        return -1;
    }
    for (i = 0; i < IWIP_KEY_SIZE; i++)
        key[i] = (uint8_t)(hexval((unsigned char)text[2 * i]) << 4 | hexval((unsigned char)text[2 * i + 1]));
    return 0;
}

int iwip_key_load(const char *path, uint8_t key[IWIP_KEY_SIZE], char *err, size_t errlen)
{
    char buf[IWIP_KEYFILE_MAX + 1], why[96];
    struct stat st;
    ssize_t got;
    size_t n = 0;
    int fd = open(path, O_RDONLY | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, errlen, "cannot read key file '%s': %s", path, strerror(errno));
        return -1;
    }
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(err, errlen, "key file '%s' is not a regular file", path);
        close(fd);
        return -1;
    }
    if (st.st_uid != geteuid() && st.st_uid != 0) {
        snprintf(err, errlen, "key file '%s' is owned by another user (uid %ld)", path, (long)st.st_uid);
        close(fd);
        return -1;
    }
    if (st.st_mode & (S_IRWXG | S_IRWXO)) {
        snprintf(err, errlen, "key file '%s' is accessible by group/others (mode %04o); chmod 600 it", path,
                 (unsigned)(st.st_mode & 07777));
        close(fd);
        return -1;
    }
    while (n < sizeof buf && (got = read(fd, buf + n, sizeof buf - n)) > 0)
        n += (size_t)got;
    close(fd);
    if (n > IWIP_KEYFILE_MAX) {
        snprintf(err, errlen, "key file '%s' is larger than %d bytes", path, IWIP_KEYFILE_MAX);
        iwip_wipe(buf, sizeof buf);
        return -1;
    }
    if (iwip_key_parse(buf, n, key, why, sizeof why) != 0) {
        snprintf(err, errlen, "key file '%s' holds %s", path, why);
        iwip_wipe(buf, sizeof buf);
        return -1;
    }
    iwip_wipe(buf, sizeof buf);
    return 0;
}

int iwip_key_generate(const char *path, int force, char *err, size_t errlen)
{
    static const char hex[] = "0123456789abcdef";
    uint8_t key[IWIP_KEY_SIZE];
    char text[2 * IWIP_KEY_SIZE + 1], tmp[4096];
    const char *target = path;
    size_t i, off = 0;
    int fd;
    if (getrandom(key, sizeof key, 0) != (ssize_t)sizeof key) {
        snprintf(err, errlen, "cannot get random bytes for a key: %s", strerror(errno));
        return -1;
    }
    for (i = 0; i < sizeof key; i++) {
        text[2 * i] = hex[key[i] >> 4];
        text[2 * i + 1] = hex[key[i] & 15];
    }
    text[2 * IWIP_KEY_SIZE] = '\n';
    iwip_wipe(key, sizeof key);
    if (force) { /* R63: a random temporary name beside the file, a few tries (never predictable) */
        int tries;
        fd = -1;
        for (tries = 0; tries < 8 && fd < 0; tries++) {
            uint8_t r[8];
            char suffix[17];
            size_t j;
            if (getrandom(r, sizeof r, 0) != (ssize_t)sizeof r) {
                snprintf(err, errlen, "cannot get random bytes for a temporary name: %s", strerror(errno));
                iwip_wipe(text, sizeof text);
                return -1;
            }
            for (j = 0; j < sizeof r; j++) {
                suffix[2 * j] = hex[r[j] >> 4];
                suffix[2 * j + 1] = hex[r[j] & 15];
            }
            suffix[16] = 0;
            if ((size_t)snprintf(tmp, sizeof tmp, "%s.%s.tmp", path, suffix) >= sizeof tmp) {
                snprintf(err, errlen, "key file path too long");
                iwip_wipe(text, sizeof text);
                return -1;
            }
            fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
            if (fd < 0 && errno != EEXIST)
                break;
        }
        if (fd < 0) {
            snprintf(err, errlen, "cannot create the temporary key file '%s' beside '%s': %s", tmp, path,
                     strerror(errno));
            iwip_wipe(text, sizeof text);
            return -1;
        }
        target = tmp;
    } else {
        fd = open(target, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
    }
    if (fd < 0) {
        if (errno == EEXIST)
            snprintf(err, errlen, "key file '%s' exists; refusing to overwrite it (use --force)", path);
        else
            snprintf(err, errlen, "cannot create key file '%s': %s", path, strerror(errno));
        iwip_wipe(text, sizeof text);
        return -1;
    }
    while (off < sizeof text) {
        ssize_t w = write(fd, text + off, sizeof text - off);
        if (w <= 0)
            break;
        off += (size_t)w;
    }
    iwip_wipe(text, sizeof text);
    if (off != sizeof text || fchmod(fd, 0600) != 0 || fsync(fd) != 0) {
        snprintf(err, errlen, "cannot write key file '%s': %s", path, strerror(errno));
        close(fd);
        unlink(target);
        return -1;
    }
    close(fd);
    if (force && rename(tmp, path) != 0) {
        snprintf(err, errlen, "cannot replace key file '%s': %s", path, strerror(errno));
        unlink(tmp);
        return -1;
    }
    return 0;
}
