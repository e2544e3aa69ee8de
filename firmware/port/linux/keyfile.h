/* Key files for the Linux port: exactly 64 hex digits (a 32-byte key), mode 0600. */
#ifndef IWIP_KEYFILE_H
#define IWIP_KEYFILE_H

#include <stddef.h>
#include <stdint.h>

#define IWIP_KEY_SIZE 32
#define IWIP_KEYFILE_MAX 4096

/* Load path into key[32]. 0 on success; -1 with a message naming the file (never key material). */
int iwip_key_load(const char *path, uint8_t key[IWIP_KEY_SIZE], char *err, size_t errlen);
/* Parse the text of a key file (R60: 64 hex digits and an optional "\n" or "\r\n"). 0 / -1. */
int iwip_key_parse(const char *text, size_t n, uint8_t key[IWIP_KEY_SIZE], char *why, size_t whylen);
/* Write a new random key: O_CREAT|O_EXCL|O_NOFOLLOW, 0600; an existing file is an error unless
 * force (then a temporary file in the same folder is renamed over it). 0 / -1. */
int iwip_key_generate(const char *path, int force, char *err, size_t errlen);

#endif
