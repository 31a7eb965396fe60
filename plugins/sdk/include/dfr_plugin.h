/*
 * dfr_plugin.h — the dfr plugin ABI, version 1, for plugins written in C or C++.
 *
 * It declares exactly the #[repr(C)] structs of the Rust SDK (plugins/sdk/src/abi.rs) and the
 * Arrow C Stream Interface (https://arrow.apache.org/docs/format/CStreamInterface.html) through
 * which tables cross. docs/plugins.md is the reference: who owns what, when each function is
 * called, the metadata JSON, the table kinds.
 *
 * A plugin library is named libdfr_plugin_<name>.so (.dylib, dfr_plugin_<name>.dll) and
 * exports one function:
 *
 *     DFR_PLUGIN_EXPORT const DfrPluginTable *dfr_plugin_entry(void);
 *
 * returning a pointer to a static table that lives as long as the library (the host never
 * unloads a library).
 */
#ifndef DFR_PLUGIN_H
#define DFR_PLUGIN_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The ABI version this header describes; a table of another version is refused. */
#define DFR_ABI_VERSION 1u

/* The name of the one symbol a plugin library exports. */
#define DFR_ENTRY_SYMBOL "dfr_plugin_entry"

/* Status codes every call returns. */
#define DFR_STATUS_OK 0               /* the call succeeded */
#define DFR_STATUS_ERROR 1            /* the plugin reports an error; the message says what */
#define DFR_STATUS_INVALID_ARGUMENT 2 /* bad parameters, bad state bytes, a null argument */
#define DFR_STATUS_PANIC 3            /* the plugin crashed inside (Rust: panicked); it is poisoned */
#define DFR_STATUS_POISONED 4         /* refused: an earlier call crashed inside the plugin */

#if defined(_WIN32)
#define DFR_PLUGIN_EXPORT __declspec(dllexport)
#else
#define DFR_PLUGIN_EXPORT __attribute__((visibility("default")))
#endif

/* ---- The Arrow C Data and C Stream Interfaces (verbatim from the Arrow specification) ---- */

#ifndef ARROW_C_DATA_INTERFACE
#define ARROW_C_DATA_INTERFACE

#define ARROW_FLAG_DICTIONARY_ORDERED 1
#define ARROW_FLAG_NULLABLE 2
#define ARROW_FLAG_MAP_KEYS_SORTED 4

struct ArrowSchema {
  /* Array type description */
  const char* format;
  const char* name;
  const char* metadata;
  int64_t flags;
  int64_t n_children;
  struct ArrowSchema** children;
  struct ArrowSchema* dictionary;

  /* Release callback */
  void (*release)(struct ArrowSchema*);
  /* Opaque producer-specific data */
  void* private_data;
};

struct ArrowArray {
  /* Array data description */
  int64_t length;
  int64_t null_count;
  int64_t offset;
  int64_t n_buffers;
  int64_t n_children;
  const void** buffers;
  struct ArrowArray** children;
  struct ArrowArray* dictionary;

  /* Release callback */
  void (*release)(struct ArrowArray*);
  /* Opaque producer-specific data */
  void* private_data;
};

#endif /* ARROW_C_DATA_INTERFACE */

#ifndef ARROW_C_STREAM_INTERFACE
#define ARROW_C_STREAM_INTERFACE

struct ArrowArrayStream {
  /* Callbacks: return 0 on success, an errno-compatible error code otherwise. */
  int (*get_schema)(struct ArrowArrayStream*, struct ArrowSchema* out);
  /* Writes the next batch (a struct array); a released array (release == NULL) ends the stream. */
  int (*get_next)(struct ArrowArrayStream*, struct ArrowArray* out);
  /* The last error's message, valid until the next call on the stream, or NULL. */
  const char* (*get_last_error)(struct ArrowArrayStream*);

  /* Release callback */
  void (*release)(struct ArrowArrayStream*);
  /* Opaque producer-specific data */
  void* private_data;
};

#endif /* ARROW_C_STREAM_INTERFACE */

/* ---- The dfr structs (plugins/sdk/src/abi.rs) ---- */

/*
 * An error from a plugin: the host passes one zeroed (status 0, message NULL, release NULL); a
 * failing call fills it with a status, a NUL-terminated UTF-8 message it allocated, and a
 * release callback freeing that message, which the host calls after reading it.
 */
typedef struct DfrError {
  uint32_t abi_version; /* DFR_ABI_VERSION of the side that filled it */
  uint32_t struct_size; /* sizeof(DfrError) of the side that filled it */
  int32_t status;       /* one of DFR_STATUS_* */
  char* message;        /* NUL-terminated UTF-8, or NULL */
  void (*release)(struct DfrError*); /* frees message; NULL when there is nothing to free */
} DfrError;

/* A byte buffer the plugin allocated (a fitted state), freed by its release callback. */
typedef struct DfrBytes {
  uint32_t abi_version; /* DFR_ABI_VERSION of the side that filled it */
  uint32_t struct_size; /* sizeof(DfrBytes) of the side that filled it */
  uint8_t* data;        /* the bytes, or NULL when len is 0 */
  size_t len;
  void (*release)(struct DfrBytes*); /* frees data; NULL when there is nothing to free */
} DfrBytes;

/*
 * The function table, version 1. A stage's life: create an instance from its parameters (a JSON
 * object, already checked by the host against the metadata's parameter schema, defaults filled
 * in); for a fitted stage fit it on a stream (learning from the rows whose split is "train") and
 * return its state, or load_state saved bytes; apply it to a stream, writing a stream back;
 * destroy it. fit and apply take ownership of *input (move it out, leaving input->release NULL,
 * and release it when done). An output stream owns everything it uses and may outlive the
 * instance. Every function but destroy returns a DFR_STATUS_* code and, on failure, fills *err.
 */
typedef struct DfrPluginTable {
  uint32_t abi_version; /* DFR_ABI_VERSION */
  uint32_t struct_size; /* sizeof(DfrPluginTable) */
  /* The metadata as NUL-terminated JSON, valid for the life of the library. */
  const char* (*metadata)(void);
  /* Creates an instance from NUL-terminated JSON parameters, writing it to *out. */
  int32_t (*create)(const char* params, void** out, DfrError* err);
  /* Fits an instance on *input (taking ownership), writing its state to *state. */
  int32_t (*fit)(void* instance, struct ArrowArrayStream* input, DfrBytes* state, DfrError* err);
  /* Restores an instance's state from bytes fit produced (the host keeps them). */
  int32_t (*load_state)(void* instance, const uint8_t* data, size_t len, DfrError* err);
  /* Applies an instance to *input (taking ownership), writing the result stream to *out. */
  int32_t (*apply)(void* instance, struct ArrowArrayStream* input, struct ArrowArrayStream* out,
                   DfrError* err);
  /* Frees an instance. */
  void (*destroy)(void* instance);
} DfrPluginTable;

/* The two fields every version of every struct starts with. */
typedef struct DfrVersionHeader {
  uint32_t abi_version;
  uint32_t struct_size;
} DfrVersionHeader;

/* The entry point's type. */
typedef const DfrPluginTable* (*DfrEntryFn)(void);

#ifdef __cplusplus
}
#endif

#endif /* DFR_PLUGIN_H */
